"""The imagined MDP of MAPLE (paper Sec. 4.3, Alg. 1, App. B.2.2) as a TorchRL model-based env.

From ``N`` start states each trajectory follows one ensemble member drawn from the elites at reset
(``model_index``; per step as an option, the TF code's behaviour). A step samples
``(r, s' - s)`` from that member's Gaussian and penalises the reward by the ensemble's
disagreement::

    r~ = r - lambda * clip(U(s, a), 0, penalty_clip),   U = max_i ||std_i(s, a)||_2

(optionally clipped to ``reward_bounds``, as the authors' code clips it to the data's range)

with the max over all members (TF) or the elites (PT) and the std over every output dimension,
the reward's included. Termination comes from the task's rule on the *unclipped* next state;
then the state is clipped to bounds from the data, and a state that left them terminates.
Rollouts keep stepping finished rows for all ``H`` steps; :func:`imagine` adds the ``valid``
mask (the terminal step is valid, later ones are not).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from torchrl_maple import keys as K
from torchrl_maple.data.stats import DatasetStats
from torchrl_maple.envs.termination import get_termination
from torchrl_maple.modules.mixed_precision import mixed_precision_policy
from torchrl_maple.precision import DEFAULT_PRECISION, check_precision
from torchrl_maple.ranges import check_interval
from torchrl_maple.world_model.gaussian import GaussianEnsemble


def default_clip_bounds(stats: DatasetStats) -> tuple[torch.Tensor, torch.Tensor]:
    """``[min(data_min - 5% range, -100), max(data_max + 5% range, 100)]`` per dimension."""
    span = stats.obs_max - stats.obs_min
    low = torch.minimum(stats.obs_min - 0.05 * span, torch.tensor(-100.0))
    high = torch.maximum(stats.obs_max + 0.05 * span, torch.tensor(100.0))
    return low.float(), high.float()


class EnsembleModelEnv(ModelBasedEnvBase):
    """Imagined rollouts of a :class:`GaussianEnsemble` with MAPLE's uncertainty penalty.

    A complete TorchRL env: given ``start_states`` (the offline data), ``reset()`` draws
    ``batch_size`` start states uniformly, with their stored previous action and recurrent
    states; ``set_seed`` seeds the start draw, the member choice and the Gaussian noise. Every key
    it writes is in its specs: ``observation``, ``prev_action``, the per-step ``penalty`` ``U``
    and ``raw_reward``, ``model_index`` and the recurrent states (also in ``state_spec``, as a
    TorchRL primer declares them). Penalty, termination and state clipping are owned by the
    constructor arguments alone.

    Args:
        model: the trained ensemble (its ``elites`` buffer chooses the members followed).
        stats: the dataset statistics (state bounds and action dim checks).
        start_states: TensorDict ``[M]`` with ``observation`` (and ``prev_action``, and the
            ``recurrent_states`` keys) that ``reset()`` draws from; ``None``: ``reset`` needs a
            start tensordict.
        batch_size: rows per rollout (``N``); ``None``: unbatched (``reset`` with a tensordict of
            any number of rows).
        recurrent_states: ``{key: shape}`` of recurrent states stored per start state (e.g.
            ``{"policy_hidden": (1, 128)}``); zero until :meth:`set_start_states` sets them.
            With them the env writes ``is_init = False``: a stored state is never reset.
        termination: env family (``"halfcheetah"``, ``"hopper"``, ``"walker2d"``, or one
            registered with ``register_termination``), an env id, or a callable rule.
        penalty_coef: ``lambda`` (MAPLE 0.25).
        penalty_clip: upper clip of ``U`` (paper 40; ``None``: no clip, as MOPO).
        reward_bounds: ``(low, high)`` to clip the penalized reward ``r~`` to (the authors'
            code: :func:`~torchrl_maple.objectives.penalized_reward_bounds` of the data);
            ``None`` (default): unclipped. ``raw_reward`` and ``penalty`` are never clipped.
        penalty_over: ``"all"`` members (TF) or ``"elites"`` (PT; computes only the elites).
        member_choice: ``"trajectory"`` (paper, Alg. 1) or ``"step"`` (TF).
        clip_bounds: ``(low, high)`` scalars or ``[do]`` tensors; default
            :func:`default_clip_bounds`.
        carry_prev_action: write ``("next", "prev_action") = action`` for recurrent policies.
        action_bounds: ``(low, high)`` of the action spec (default ``(-1, 1)``).
        chunk_size: rows per ensemble chunk (default: ``auto_chunk_size(E)``).
        device: torch device.
        precision: ``"bf16"`` (default): the ensemble's products in bfloat16, its log-variance
            bounds, std, penalty, sample and the next state in float32; ``"fp32"``.

    A custom uncertainty penalty: subclass and override :meth:`uncertainty`.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_maple.data import collect_dataset
        >>> ds = collect_dataset("Pendulum-v1", 200, progress=False)
        >>> model = GaussianEnsemble(3, 1, num_members=3, hidden=16, layers=2, stats=ds.stats)
        >>> env = EnsembleModelEnv(model, stats=ds.stats, termination="none",
        ...                        start_states=ds.data, batch_size=5)
        >>> check_env_specs(env)
        >>> traj = imagine(env, None, None, horizon=4)
        >>> traj["valid"].shape, traj["next", "penalty"].shape
        (torch.Size([5, 4]), torch.Size([5, 4, 1]))
    """

    def __init__(
        self,
        model: GaussianEnsemble,
        *,
        stats: DatasetStats,
        start_states: TensorDictBase | None = None,
        batch_size: int | Sequence[int] | None = None,
        recurrent_states: Mapping[str, Sequence[int]] | None = None,
        termination: str | Callable = "halfcheetah",
        penalty_coef: float = 0.25,
        penalty_clip: float | None = 40.0,
        reward_bounds: tuple[float, float] | None = None,
        penalty_over: str = "all",
        member_choice: str = "trajectory",
        clip_bounds=None,
        carry_prev_action: bool = True,
        action_bounds: tuple[float, float] = (-1.0, 1.0),
        chunk_size: int | None = None,
        device="cpu",
        precision: str = DEFAULT_PRECISION,
    ):
        batch = torch.Size([] if batch_size is None else _as_size(batch_size))
        super().__init__(model, device=device, batch_size=batch)
        self.precision = check_precision(precision)
        _check_options(model, stats, penalty_over, member_choice, penalty_coef, penalty_clip)
        self.termination_fn = get_termination(termination)
        self.penalty_coef, self.penalty_clip = float(penalty_coef), penalty_clip
        self.reward_bounds = check_interval("reward_bounds", reward_bounds)
        self.penalty_over, self.member_choice = penalty_over, member_choice
        self.carry_prev_action, self.chunk_size = carry_prev_action, chunk_size
        self.recurrent_states = {k: tuple(v) for k, v in (recurrent_states or {}).items()}
        low, high = default_clip_bounds(stats) if clip_bounds is None else clip_bounds
        do = model.obs_dim
        self.register_buffer(
            "obs_low", torch.as_tensor(low, dtype=torch.float32).expand(do).clone()
        )
        self.register_buffer(
            "obs_high", torch.as_tensor(high, dtype=torch.float32).expand(do).clone()
        )
        self.generator: torch.Generator | None = None
        self.start_states = None if start_states is None else self._start_pool(start_states)
        self._make_specs(action_bounds)

    def _make_specs(self, action_bounds) -> None:
        do, da, b = self.model.obs_dim, self.model.act_dim, self.batch_size
        member = Categorical(self.model.num_members, shape=b, dtype=torch.int64)
        obs = {
            K.OBSERVATION: Unbounded((*b, do)),
            K.PENALTY: Unbounded((*b, 1)),
            K.RAW_REWARD: Unbounded((*b, 1)),
            K.MODEL_INDEX: member.clone(),
        }
        if self.carry_prev_action:
            obs[K.PREV_ACTION] = Unbounded((*b, da))
        state = {K.MODEL_INDEX: member.clone()}
        for key, shape in self.recurrent_states.items():
            obs[key] = Unbounded((*b, *shape))
            state[key] = Unbounded((*b, *shape))
        if self.recurrent_states:
            obs[K.IS_INIT] = Categorical(2, shape=(*b, 1), dtype=torch.bool)
        self.observation_spec = Composite(obs, shape=b)
        self.state_spec = Composite(state, shape=b)
        self.action_spec = Bounded(*action_bounds, shape=(*b, da))
        self.reward_spec = Unbounded((*b, 1))

    @property
    def model(self) -> GaussianEnsemble:
        return self.world_model

    def _start_pool(self, data: TensorDictBase) -> TensorDictBase:
        if K.OBSERVATION not in data.keys() or data[K.OBSERVATION].ndim != 2:
            raise ValueError(
                "start_states must be a TensorDict [M] with 'observation' [M, obs_dim]"
            )
        obs = data[K.OBSERVATION]
        if obs.shape[-1] != self.model.obs_dim or obs.shape[0] < 1:
            raise ValueError(
                f"start_states 'observation' must be [M >= 1, {self.model.obs_dim}], "
                f"got {tuple(obs.shape)}"
            )
        m = obs.shape[0]
        pool = TensorDict({K.OBSERVATION: obs}, batch_size=[m], device=self.device)
        if self.carry_prev_action:
            prev = data.get(K.PREV_ACTION, None)
            pool[K.PREV_ACTION] = obs.new_zeros(m, self.model.act_dim) if prev is None else prev
        for key, shape in self.recurrent_states.items():
            value = data.get(key, None)
            pool[key] = obs.new_zeros(m, *shape) if value is None else value
        return pool

    def set_start_states(self, key: str, value: torch.Tensor) -> None:
        """Store the recurrent state ``key`` ``[M, *shape]`` of every start state (e.g. after
        re-inferring the offline hidden states, App. B.2.3)."""
        if self.start_states is None or key not in self.recurrent_states:
            raise KeyError(
                f"{key!r} is not a recurrent state of this env (declared: "
                f"{sorted(self.recurrent_states)}; pass recurrent_states= and start_states=)"
            )
        expected = (self.start_states.shape[0], *self.recurrent_states[key])
        if tuple(value.shape) != expected:
            raise ValueError(f"{key!r} must be {expected}, got {tuple(value.shape)}")
        self.start_states.set(key, value.to(self.device))

    def _set_seed(self, seed: int | None) -> None:
        """Seed the env's own RNG: start draws, member choice and Gaussian noise."""
        self.generator = torch.Generator(device=self.device)
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))

    def _draw_members(self, shape) -> torch.Tensor:
        elites = self.model.elites.to(self.device)
        pick = torch.randint(
            elites.numel(), tuple(shape), generator=self.generator, device=self.device
        )
        return elites[pick]

    def _draw_starts(self) -> TensorDictBase:
        if self.start_states is None:
            raise ValueError(
                "EnsembleModelEnv.reset() without a tensordict needs start_states (the offline "
                "data) at construction; or pass a start tensordict holding 'observation'"
            )
        n = self.start_states.shape[0]
        idx = torch.randint(n, tuple(self.batch_size), generator=self.generator, device=self.device)
        return self.start_states[idx]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is None or K.OBSERVATION not in tensordict.keys():
            if tensordict is not None and self.start_states is None:
                raise ValueError(
                    "EnsembleModelEnv.reset needs a start tensordict holding "
                    "'observation' [N, obs_dim] (the imagined rollouts' start states)"
                )
            tensordict = self._draw_starts()
        obs = tensordict[K.OBSERVATION]
        if obs.shape[-1] != self.model.obs_dim or (obs.dim() != 2 and not self.batch_size):
            raise ValueError(
                f"start 'observation' must be [N, {self.model.obs_dim}], got {tuple(obs.shape)}"
            )
        batch = obs.shape[:-1]
        out = TensorDict(
            {K.OBSERVATION: obs, K.MODEL_INDEX: self._draw_members(batch)},
            batch_size=batch,
            device=self.device,
        )
        zero = obs.new_zeros(*batch, 1)
        out[K.PENALTY], out[K.RAW_REWARD] = zero, zero.clone()
        if self.carry_prev_action:
            prev = tensordict.get(K.PREV_ACTION, None)
            out[K.PREV_ACTION] = obs.new_zeros(*batch, self.model.act_dim) if prev is None else prev
        for key, shape in self.recurrent_states.items():
            value = tensordict.get(key, None)
            out[key] = obs.new_zeros(*batch, *shape) if value is None else value
        if self.recurrent_states:
            out[K.IS_INIT] = torch.zeros(*batch, 1, dtype=torch.bool, device=self.device)
        for key in (K.DONE, K.TERMINATED):
            out[key] = torch.zeros(*batch, 1, dtype=torch.bool, device=self.device)
        return out

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Finished rows keep stepping (masked by ``valid``); imagined rollouts never reset."""
        return tensordict

    def _post_step_mdp_hooks(
        self, tensordict: TensorDictBase, tensordict_: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        """Carry every other ``("next", key)`` the policy wrote (e.g. a GRU's
        ``("next", "policy_hidden")`` when the env does not declare it) to the root of the next
        step, as a declared recurrent state is."""
        carried = self._spec_keys | _NEXT_ONLY
        for key in tensordict.get(K.NEXT).keys(True, True):
            if key not in carried:
                tensordict_.set(key, tensordict.get((K.NEXT, *_as_tuple(key))))
        return tensordict, tensordict_

    @property
    def _spec_keys(self) -> set:
        return set(self.observation_spec.keys(True, True)) | set(self.state_spec.keys(True, True))

    def uncertainty(self, std_norm: torch.Tensor) -> torch.Tensor:
        """The penalty ``clip(U, 0, penalty_clip)`` from ``U = max_i ||std_i||`` ``[N, 1]``."""
        return std_norm.clamp(min=0.0, max=self.penalty_clip)

    @property
    def penalty_members(self) -> torch.Tensor | None:
        """The members ``U`` maxes over: the elites (``penalty_over="elites"``), else None (all)."""
        return self.model.elites.to(self.device) if self.penalty_over == "elites" else None

    def penalize(
        self, reward: torch.Tensor, std_norm: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(clip(U), r - lambda * clip(U))`` ``[N, 1]`` each, the penalized reward clamped to
        ``reward_bounds`` where the env has them (the step's reward; also
        :func:`~torchrl_maple.envs.penalty_check.penalized_data_reward`'s)."""
        penalty = self.uncertainty(std_norm)
        penalized = reward - self.penalty_coef * penalty
        if self.reward_bounds is not None:
            penalized = penalized.clamp(*self.reward_bounds)
        return penalty, penalized

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        do, da = self.model.obs_dim, self.model.act_dim
        obs = tensordict[K.OBSERVATION].reshape(-1, do)
        act = tensordict[K.ACTION].reshape(-1, da)
        member = tensordict[K.MODEL_INDEX].reshape(-1)
        if self.member_choice == "step":
            member = self._draw_members(member.shape)
        with torch.autocast(obs.device.type, enabled=False):
            reward, delta, std_norm = self.model.sample_step(
                obs,
                act,
                member,
                penalty_members=self.penalty_members,
                chunk_size=self.chunk_size,
                generator=self.generator,
                precision=self.precision,  # its own casts; autocast off
            )
        next_obs = obs + delta
        penalty, penalized = self.penalize(reward, std_norm)
        terminated = self.termination_fn(obs, act, next_obs).reshape(-1, 1).to(torch.bool)
        out = (next_obs, reward, penalty, penalized, terminated, member)
        return self._step_output(tensordict, *out)

    def _step_output(
        self,
        tensordict: TensorDictBase,
        next_obs: torch.Tensor,
        reward: torch.Tensor,
        penalty: torch.Tensor,
        penalized: torch.Tensor,
        terminated: torch.Tensor,
        member: torch.Tensor,
    ) -> TensorDictBase:
        """The step's output (rows ``[N, ...]`` reshaped to the input's batch): a next state
        outside the state bounds ends its trajectory and is clipped to them (NaN to finite);
        recurrent states and the previous action are carried."""
        out_of_bounds = ~((next_obs >= self.obs_low) & (next_obs <= self.obs_high)).all(-1, True)
        terminated = terminated | out_of_bounds
        next_obs = torch.nan_to_num(next_obs).clamp_(self.obs_low, self.obs_high)
        out = TensorDict(
            {
                K.OBSERVATION: next_obs,
                K.REWARD: penalized,
                K.RAW_REWARD: reward,
                K.PENALTY: penalty,
                K.TERMINATED: terminated,
                K.DONE: terminated.clone(),
                K.MODEL_INDEX: member,
            },
            batch_size=[next_obs.shape[0]],
            device=self.device,
        ).reshape(tensordict.batch_size)
        if self.carry_prev_action:
            out[K.PREV_ACTION] = tensordict[K.ACTION]
        self._carry_states(tensordict, out)
        return out

    def _carry_states(self, tensordict: TensorDictBase, out: TensorDictBase) -> None:
        """Recurrent states the policy did not step (e.g. the critics' GRU state) are carried
        unchanged; the policy's own ``("next", key)`` prevails."""
        if not self.recurrent_states:
            return
        preset = tensordict.get(K.NEXT, None)
        for key in self.recurrent_states:
            if preset is None or key not in preset.keys():
                out[key] = tensordict[key]
        out[K.IS_INIT] = torch.zeros(*out.batch_size, 1, dtype=torch.bool, device=self.device)


_NEXT_ONLY = {K.REWARD, K.RAW_REWARD, K.PENALTY, K.DONE, K.TERMINATED, K.TRUNCATED}


def _as_tuple(key) -> tuple:
    return key if isinstance(key, tuple) else (key,)


def _check_options(model, stats, penalty_over, member_choice, penalty_coef, penalty_clip) -> None:
    if not isinstance(model, GaussianEnsemble):
        raise TypeError(f"EnsembleModelEnv needs a GaussianEnsemble, got {type(model).__name__}")
    if penalty_over not in ("all", "elites"):
        raise ValueError(f"penalty_over must be 'all' or 'elites', got {penalty_over!r}")
    if member_choice not in ("trajectory", "step"):
        raise ValueError(f"member_choice must be 'trajectory' or 'step', got {member_choice!r}")
    if penalty_coef < 0 or (penalty_clip is not None and penalty_clip < 0):
        raise ValueError(
            f"penalty_coef and penalty_clip must be >= 0, got {penalty_coef}, {penalty_clip}"
        )
    if stats.obs_mean.numel() != model.obs_dim or stats.action_mean.numel() != model.act_dim:
        raise ValueError(
            f"dataset stats have obs/action dims {stats.obs_mean.numel()}/"
            f"{stats.action_mean.numel()} but the model has {model.obs_dim}/{model.act_dim}"
        )


def _as_size(batch_size) -> tuple[int, ...]:
    size = (batch_size,) if isinstance(batch_size, int) else tuple(batch_size)
    if not size or any(not isinstance(n, int) or n < 1 for n in size):
        raise ValueError(f"batch_size must be a positive int (rollout rows), got {batch_size!r}")
    return size


def imagine(
    env: EnsembleModelEnv, start_td: TensorDictBase | None, policy, horizon: int
) -> TensorDictBase:
    """``H`` imagined steps from every row of ``start_td`` -> TensorDict ``[N, H]`` with ``valid``.

    ``start_td=None`` draws the env's ``batch_size`` start states (``reset()``). ``policy`` is
    any TensorDict module (``None``: uniform random actions), run under
    ``autocast(env.precision)`` (bf16: its hidden products in bfloat16; the model step manages
    its own precision). Keys of ``start_td`` beyond the
    observation (hidden states, ``is_init``) are passed through to the first step; recurrent
    ``("next", key)`` outputs of the policy carry over to the next step.
    ``valid[:, t]`` is True up to and including the first terminal step.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if policy is not None:
        policy = mixed_precision_policy(policy, getattr(env, "precision", "fp32"), env.device)
    with torch.no_grad():
        td = env.reset() if start_td is None else env.reset(start_td.clone(False))
        traj = env.rollout(
            horizon, policy, auto_reset=False, tensordict=td, break_when_any_done=False
        )
    return add_valid_mask(traj)


def add_valid_mask(traj: TensorDictBase) -> TensorDictBase:
    """Write ``valid [N, H]``: True up to and including each row's first done step."""
    done = traj[K.NEXT_DONE].squeeze(-1).to(torch.int32)
    traj[K.VALID] = (done.cumsum(-1) - done) == 0
    return traj
