"""The imagined MDP of MAPLE (paper Sec. 4.3, Alg. 1, App. B.2.2) as a TorchRL model-based env.

From ``N`` start states each trajectory follows one ensemble member drawn from the elites at reset
(``model_index``; per step as an option, the TF code's behaviour). A step samples
``(r, s' - s)`` from that member's Gaussian and penalises the reward by the ensemble's
disagreement::

    r~ = r - lambda * clip(U(s, a), 0, penalty_clip),   U = max_i ||std_i(s, a)||_2

with the max over all members (TF) or the elites (PT) and the std over every output dimension,
the reward's included. Termination comes from the task's rule on the *unclipped* next state;
then the state is clipped to bounds from the data, and a state that left them terminates.
Rollouts keep stepping finished rows for all ``H`` steps; :func:`imagine` adds the ``valid``
mask (the terminal step is valid, later ones are not).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from torchrl_maple import keys as K
from torchrl_maple.data.stats import DatasetStats
from torchrl_maple.envs.termination import get_termination
from torchrl_maple.modules.dynamics import GaussianEnsemble


def default_clip_bounds(stats: DatasetStats) -> tuple[torch.Tensor, torch.Tensor]:
    """``[min(data_min - 5% range, -100), max(data_max + 5% range, 100)]`` per dimension."""
    span = stats.obs_max - stats.obs_min
    low = torch.minimum(stats.obs_min - 0.05 * span, torch.tensor(-100.0))
    high = torch.maximum(stats.obs_max + 0.05 * span, torch.tensor(100.0))
    return low.float(), high.float()


class EnsembleModelEnv(ModelBasedEnvBase):
    """Imagined rollouts of a :class:`GaussianEnsemble` with MAPLE's uncertainty penalty.

    Args:
        model: the trained ensemble (its ``elites`` buffer chooses the members followed).
        stats: the dataset statistics (state bounds and action dim checks).
        termination: env family (``"halfcheetah"``, ``"hopper"``, ``"walker2d"``, or one
            registered with ``register_termination``), an env id, or a callable rule.
        penalty_coef: ``lambda`` (MAPLE 0.25).
        penalty_clip: upper clip of ``U`` (paper 40; ``None``: no clip, as MOPO).
        penalty_over: ``"all"`` members (TF) or ``"elites"`` (PT; computes only the elites).
        member_choice: ``"trajectory"`` (paper, Alg. 1) or ``"step"`` (TF).
        clip_bounds: ``(low, high)`` scalars or ``[do]`` tensors; default
            :func:`default_clip_bounds`.
        carry_prev_action: write ``("next", "prev_action") = action`` for recurrent policies.
        action_bounds: ``(low, high)`` of the action spec (default ``(-1, 1)``).
        chunk_size: rows per ensemble chunk (default: ``auto_chunk_size(E)``).
        device: torch device.

    Examples:
        >>> from torchrl_maple.data import collect_dataset
        >>> ds = collect_dataset("Pendulum-v1", 200, progress=False)
        >>> model = GaussianEnsemble(3, 1, num_members=3, hidden=16, layers=2, stats=ds.stats)
        >>> env = EnsembleModelEnv(model, stats=ds.stats, termination="none")
        >>> start = ds.data[:5].select("observation", "prev_action")
        >>> traj = imagine(env, start, None, horizon=4)
        >>> traj["valid"].shape, traj["next", "penalty"].shape
        (torch.Size([5, 4]), torch.Size([5, 4, 1]))
    """

    def __init__(
        self,
        model: GaussianEnsemble,
        *,
        stats: DatasetStats,
        termination: str | Callable = "halfcheetah",
        penalty_coef: float = 0.25,
        penalty_clip: float | None = 40.0,
        penalty_over: str = "all",
        member_choice: str = "trajectory",
        clip_bounds=None,
        carry_prev_action: bool = True,
        action_bounds: tuple[float, float] = (-1.0, 1.0),
        chunk_size: int | None = None,
        device="cpu",
    ):
        super().__init__(model, device=device, batch_size=None)
        _check_options(model, stats, penalty_over, member_choice, penalty_coef, penalty_clip)
        self.termination_fn = get_termination(termination)
        self.penalty_coef, self.penalty_clip = float(penalty_coef), penalty_clip
        self.penalty_over, self.member_choice = penalty_over, member_choice
        self.carry_prev_action, self.chunk_size = carry_prev_action, chunk_size
        low, high = default_clip_bounds(stats) if clip_bounds is None else clip_bounds
        do, da = model.obs_dim, model.act_dim
        self.register_buffer(
            "obs_low", torch.as_tensor(low, dtype=torch.float32).expand(do).clone()
        )
        self.register_buffer(
            "obs_high", torch.as_tensor(high, dtype=torch.float32).expand(do).clone()
        )
        self.generator: torch.Generator | None = None
        obs_spec = {K.OBSERVATION: Unbounded((do,))}
        if carry_prev_action:
            obs_spec[K.PREV_ACTION] = Unbounded((da,))
        self.observation_spec = Composite(obs_spec, shape=())
        self.state_spec = Composite(
            {K.MODEL_INDEX: Categorical(model.num_members, shape=())}, shape=()
        )
        self.action_spec = Bounded(*action_bounds, shape=(da,))
        self.reward_spec = Unbounded((1,))

    @property
    def model(self) -> GaussianEnsemble:
        return self.world_model

    def set_seed_generator(self, seed: int) -> None:
        """Seed the env's own RNG (member draws and Gaussian noise)."""
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed))

    def _draw_members(self, n: int) -> torch.Tensor:
        elites = self.model.elites.to(self.device)
        pick = torch.randint(elites.numel(), (n,), generator=self.generator, device=self.device)
        return elites[pick]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is None or K.OBSERVATION not in tensordict.keys():
            raise ValueError(
                "EnsembleModelEnv.reset needs a start tensordict holding "
                "'observation' [N, obs_dim] (the imagined rollouts' start states)"
            )
        obs = tensordict[K.OBSERVATION]
        if obs.dim() != 2 or obs.shape[-1] != self.model.obs_dim:
            raise ValueError(
                f"start 'observation' must be [N, {self.model.obs_dim}], got {tuple(obs.shape)}"
            )
        n = obs.shape[0]
        out = TensorDict(
            {K.OBSERVATION: obs, K.MODEL_INDEX: self._draw_members(n)},
            batch_size=[n],
            device=self.device,
        )
        if self.carry_prev_action:
            prev = tensordict.get(K.PREV_ACTION, None)
            out[K.PREV_ACTION] = obs.new_zeros(n, self.model.act_dim) if prev is None else prev
        for key in (K.DONE, K.TERMINATED):
            out[key] = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        return out

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Finished rows keep stepping (masked by ``valid``); imagined rollouts never reset."""
        return tensordict

    def _post_step_mdp_hooks(
        self, tensordict: TensorDictBase, tensordict_: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        """Carry every other ``("next", key)`` the policy wrote (e.g. a GRU's
        ``("next", "policy_hidden")``) to the root of the next step, as a state spec would."""
        carried = self._spec_keys | _NEXT_ONLY
        for key in tensordict.get(K.NEXT).keys(True, True):
            if key not in carried:
                tensordict_.set(key, tensordict.get((K.NEXT, *_as_tuple(key))))
        return tensordict, tensordict_

    @property
    def _spec_keys(self) -> set:
        return set(self.observation_spec.keys(True, True)) | set(self.state_spec.keys(True, True))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs, act = tensordict[K.OBSERVATION], tensordict[K.ACTION]
        member = tensordict[K.MODEL_INDEX]
        if self.member_choice == "step":
            member = self._draw_members(obs.shape[0])
        elites = self.model.elites.to(self.device) if self.penalty_over == "elites" else None
        reward, delta, std_norm = self.model.sample_step(
            obs,
            act,
            member,
            penalty_members=elites,
            chunk_size=self.chunk_size,
            generator=self.generator,
        )
        next_obs = obs + delta
        penalty = std_norm.clamp(min=0.0, max=self.penalty_clip)
        terminated = self.termination_fn(obs, act, next_obs).reshape(-1, 1).to(torch.bool)
        out_of_bounds = ~((next_obs >= self.obs_low) & (next_obs <= self.obs_high)).all(-1, True)
        terminated = terminated | out_of_bounds
        next_obs = torch.nan_to_num(next_obs).clamp_(self.obs_low, self.obs_high)
        out = TensorDict(
            {
                K.OBSERVATION: next_obs,
                K.REWARD: reward - self.penalty_coef * penalty,
                K.RAW_REWARD: reward,
                K.PENALTY: penalty,
                K.TERMINATED: terminated,
                K.DONE: terminated.clone(),
                K.MODEL_INDEX: member,
            },
            batch_size=tensordict.batch_size,
            device=self.device,
        )
        if self.carry_prev_action:
            out[K.PREV_ACTION] = act
        return out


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


def imagine(
    env: EnsembleModelEnv, start_td: TensorDictBase, policy, horizon: int
) -> TensorDictBase:
    """``H`` imagined steps from every row of ``start_td`` -> TensorDict ``[N, H]`` with ``valid``.

    ``policy`` is any TensorDict module (``None``: uniform random actions). Keys of ``start_td``
    beyond the observation (hidden states, ``is_init``) are passed through to the first step;
    recurrent ``("next", key)`` outputs of the policy carry over to the next step.
    ``valid[:, t]`` is True up to and including the first terminal step.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    with torch.no_grad():
        td = env.reset(start_td.clone(False))
        traj = env.rollout(
            horizon, policy, auto_reset=False, tensordict=td, break_when_any_done=False
        )
    done = traj[K.NEXT_DONE].squeeze(-1).to(torch.int32)
    traj[K.VALID] = (done.cumsum(-1) - done) == 0
    return traj
