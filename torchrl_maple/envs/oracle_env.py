"""The true simulator as MAPLE's / MOPO's "world model": an oracle-dynamics model env.

MAPLE (paper Sec. 4.3, Alg. 1) and MOPO learn their policy in an imagined MDP built from a
learned ensemble (:class:`~torchrl_maple.envs.EnsembleModelEnv`). Putting the real MuJoCo
simulator in the ensemble's place answers how much of a score gap is the model's error: with the
oracle every imagined step is a real one, so whatever is left is the policy optimisation's.

The gymnasium v5 locomotion tasks observe ``s = qpos[1:] ++ qvel`` (the x position excluded;
Hopper and Walker2d clip ``qvel`` to ``[-10, 10]``). Their dynamics do not depend on x, so a
state is set as ``qpos = [0, s[:nq - 1]]``, ``qvel = s[nq - 1:]`` and stepped ``frame_skip``
times with ``ctrl = a``, as ``MujocoEnv.do_simulation`` does. The reward is gymnasium's::

    r = w_fwd * (x' - 0) / dt - w_ctrl * ||a||^2   (+ healthy_reward * healthy(s'), hopper/walker)

with ``dt = timestep * frame_skip``; ``terminated = not healthy(s')`` for Hopper and Walker2d
(from the simulator's state, as gymnasium computes it), never for HalfCheetah. A step of ``N``
rows is one :func:`mujoco.rollout.rollout` call (C++, no Python work per row).

A state whose velocity the observation clipped (``|qvel| > 10``, Hopper/Walker2d) cannot be set
exactly: the oracle steps the clipped one. Envs whose state the observation does not determine
are refused (:func:`check_oracle_env`): Ant and Humanoid (contact forces and body inertias in
the observation, x and y excluded), Swimmer (x and y excluded), non-MuJoCo envs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs.model_based import ModelBasedEnvBase

from torchrl_maple import keys as K
from torchrl_maple.data.d4rl_io import OfflineDataset
from torchrl_maple.data.stats import DatasetStats
from torchrl_maple.envs.model_env import EnsembleModelEnv, _as_size, default_clip_bounds
from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import check_interval

ORACLE_FAMILIES = ("halfcheetah", "hopper", "walker2d")
"""The env families whose state and reward the oracle rebuilds from an observation."""
_FIX = "use world_model=oracle with HalfCheetah-v5, Hopper-v5 or Walker2d-v5, or a learned model"


@dataclass(frozen=True)
class _RewardRule:
    """gymnasium v5's reward and health settings of one env (read from the env itself)."""

    forward_weight: float
    ctrl_weight: float
    healthy_reward: float = 0.0
    z_range: tuple[float, float] | None = None
    angle_range: tuple[float, float] | None = None
    state_range: tuple[float, float] | None = None  # hopper: qpos[2:] ++ qvel
    velocity_clip: float | None = None  # the observation's clip of qvel


def _refuse(env_id: str, why: str) -> ConfigError:
    return ConfigError(
        "world_model",
        "oracle",
        f"the state of {env_id} cannot be set from its observation: {why}",
        _FIX,
    )


def check_oracle_env(env_id: str):
    """The gymnasium env ``env_id`` (unwrapped) if the oracle can rebuild its state, else
    :class:`~torchrl_maple.errors.ConfigError` naming why.

    Accepted: a MuJoCo env whose observation is exactly ``qpos[1:] ++ qvel`` and whose reward
    rule is known (:data:`ORACLE_FAMILIES`)."""
    import gymnasium as gym

    from torchrl_maple.data import env_family, resolve_gym_id

    gym_id = resolve_gym_id(env_id)
    env = gym.make(gym_id).unwrapped
    model = getattr(env, "model", None)
    if model is None or not hasattr(env, "frame_skip"):
        raise _refuse(gym_id, "it is not a MuJoCo env (no simulator state to set)")
    parts = dict(getattr(env, "observation_structure", None) or {})
    extra = sorted(set(parts) - {"skipped_qpos", "qpos", "qvel"})
    if extra:
        raise _refuse(gym_id, f"its observation also holds {extra} (e.g. contact forces)")
    expected = {"skipped_qpos": 1, "qpos": model.nq - 1, "qvel": model.nv}
    if parts != expected:
        raise _refuse(
            gym_id, f"its observation is {parts}, not the full qpos[1:] and qvel ({expected})"
        )
    if env_family(gym_id) not in ORACLE_FAMILIES or not hasattr(env, "_ctrl_cost_weight"):
        raise _refuse(gym_id, f"no reward rule for it (known: {list(ORACLE_FAMILIES)}, v5)")
    return env


def _reward_rule(env) -> _RewardRule:
    rule = {"forward_weight": env._forward_reward_weight, "ctrl_weight": env._ctrl_cost_weight}
    if hasattr(env, "_healthy_z_range"):  # hopper, walker2d
        if not env._terminate_when_unhealthy:
            raise ConfigError(
                "world_model", "oracle", "needs terminate_when_unhealthy=True (the default)"
            )
        rule.update(
            healthy_reward=env._healthy_reward,
            z_range=tuple(env._healthy_z_range),
            angle_range=tuple(env._healthy_angle_range),
            state_range=tuple(getattr(env, "_healthy_state_range", ()) or ()) or None,
            velocity_clip=10.0,  # Hopper-v5 / Walker2d-v5 _get_obs: np.clip(qvel, -10, 10)
        )
    return _RewardRule(**rule)


def _open_range(x: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    return (bounds[0] < x) & (x < bounds[1])


class MujocoOracle(nn.Module):
    """The MuJoCo simulator of ``env_id`` as a one-member deterministic "ensemble".

    It has the attributes the model env reads from a :class:`GaussianEnsemble` (``obs_dim``,
    ``act_dim``, ``num_members = 1``, ``elites = [0]``) and its :meth:`sample_step`, so the
    start-up penalty check runs on it unchanged (its uncertainty is 0).

    Args:
        env_id: a gymnasium id or dataset name of HalfCheetah, Hopper or Walker2d (v5).
        threads: MuJoCo threads stepping the rows (one ``MjData`` each).

    Raises:
        ConfigError: an env whose state the observation does not determine.
    """

    def __init__(self, env_id: str, threads: int = 1):
        super().__init__()
        import mujoco
        from mujoco import rollout

        if not isinstance(threads, int) or threads < 1:
            raise ConfigError("world_model.threads", threads, "must be a positive int", "use 1")
        env = check_oracle_env(env_id)
        self.env_id = env.spec.id if env.spec is not None else str(env_id)
        self.rule = _reward_rule(env)
        self._mj, self._rollout = mujoco, rollout
        self.mj_model = env.model
        self.frame_skip, self.dt = int(env.frame_skip), float(env.dt)
        self.nq, self.nv = int(env.model.nq), int(env.model.nv)
        self.obs_dim, self.act_dim = self.nq - 1 + self.nv, int(env.model.nu)
        self.num_members = 1
        self.register_buffer("elites", torch.zeros(1, dtype=torch.long))
        self._datas = [mujoco.MjData(env.model) for _ in range(threads)]
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._nstate = mujoco.mj_stateSize(env.model, spec)
        self._qpos_at = mujoco.mj_stateSize(env.model, mujoco.mjtState.mjSTATE_TIME)
        template = np.empty(self._nstate)
        mujoco.mj_getState(env.model, self._datas[0], template, spec)
        self._template = template  # act, mocap, ...: the model's defaults

    def simulate(
        self, obs: np.ndarray, act: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One env step from each row: ``obs [N, do]``, ``act [N, da]`` (float64) ->
        ``(next_obs [N, do], reward [N], terminated [N] bool)``."""
        n, q0 = obs.shape[0], self._qpos_at
        state = np.repeat(self._template[None], n, axis=0)
        state[:, q0] = 0.0  # the unobserved x position
        state[:, q0 + 1 : q0 + self.nq] = obs[:, : self.nq - 1]
        state[:, q0 + self.nq : q0 + self.nq + self.nv] = obs[:, self.nq - 1 :]
        control = np.ascontiguousarray(act[:, None, :])
        datas = self._datas[0] if len(self._datas) == 1 else self._datas
        out, _ = self._rollout.rollout(self.mj_model, datas, state, control, nstep=self.frame_skip)
        last = out[:, -1]
        qpos, qvel = last[:, q0 : q0 + self.nq], last[:, q0 + self.nq : q0 + self.nq + self.nv]
        rule = self.rule
        velocity = qvel if rule.velocity_clip is None else np.clip(qvel, -10.0, 10.0)
        next_obs = np.concatenate([qpos[:, 1:], velocity], axis=1)
        reward = rule.forward_weight * qpos[:, 0] / self.dt
        reward = reward - rule.ctrl_weight * np.square(act).sum(-1)
        terminated = np.zeros(n, dtype=bool)
        if rule.z_range is not None:
            healthy = _open_range(qpos[:, 1], rule.z_range)
            healthy &= _open_range(qpos[:, 2], rule.angle_range)
            if rule.state_range is not None:
                full = np.concatenate([qpos[:, 2:], qvel], axis=1)
                healthy &= _open_range(full, rule.state_range).all(-1)
            reward = reward + rule.healthy_reward * healthy
            terminated = ~healthy
        return next_obs, reward, terminated

    def step(
        self, obs: torch.Tensor, act: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`simulate` on tensors: ``[N, do]``, ``[N, da]`` -> ``(reward [N, 1],
        next_obs [N, do], terminated [N, 1])`` in float32 on ``obs``'s device."""
        as_np = lambda x: np.ascontiguousarray(x.detach().cpu().double().numpy())  # noqa: E731
        next_obs, reward, terminated = self.simulate(as_np(obs), as_np(act))
        device = obs.device
        return (
            torch.from_numpy(reward).float().unsqueeze(-1).to(device),
            torch.from_numpy(next_obs).float().to(device),
            torch.from_numpy(terminated).unsqueeze(-1).to(device),
        )

    def sample_step(self, obs, act, member=None, **unused):
        """The :class:`GaussianEnsemble` interface: ``(reward [N, 1], s' - s [N, do],
        uncertainty [N, 1] = 0)`` (``member``, ``generator``, ``precision``, ... are unused)."""
        reward, next_obs, _ = self.step(obs, act)
        return reward, next_obs - obs.float(), torch.zeros_like(reward)


class OracleModelEnv(EnsembleModelEnv):
    """:class:`EnsembleModelEnv`'s MDP with the real simulator in the ensemble's place.

    The same TorchRL env (specs, start states drawn from the data with their previous action
    and recurrent states, ``model_index`` (always 0), ``penalty``, ``raw_reward``, state bounds
    and ``check_env_specs``), whose step is :meth:`MujocoOracle.step`. The penalty is 0: a
    perfect model has no uncertainty, and MAPLE's / MOPO's ``r - lambda * U`` is ``r``; the
    hook stays (override :meth:`uncertainty`). Termination is the env's own rule on the
    simulator's state; as in the model env, a next state outside the bounds also terminates
    and is clipped to them.

    Args:
        oracle: the simulator (:class:`MujocoOracle`).
        stats: the dataset statistics (state bounds; dims checked against the oracle's).
        start_states, batch_size, recurrent_states, reward_bounds, clip_bounds,
        carry_prev_action, action_bounds, device: as :class:`EnsembleModelEnv`.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_maple.data import collect_dataset
        >>> ds = collect_dataset("Hopper-v5", 300, progress=False)
        >>> env = OracleModelEnv(MujocoOracle("Hopper-v5"), stats=ds.stats,
        ...                      start_states=ds.data, batch_size=4)
        >>> check_env_specs(env)
    """

    def __init__(
        self,
        oracle: MujocoOracle,
        *,
        stats: DatasetStats,
        start_states: TensorDictBase | None = None,
        batch_size: int | Sequence[int] | None = None,
        recurrent_states: Mapping[str, Sequence[int]] | None = None,
        reward_bounds: tuple[float, float] | None = None,
        clip_bounds=None,
        carry_prev_action: bool = True,
        action_bounds: tuple[float, float] = (-1.0, 1.0),
        device="cpu",
    ):
        if not isinstance(oracle, MujocoOracle):
            raise TypeError(f"OracleModelEnv needs a MujocoOracle, got {type(oracle).__name__}")
        dims = (stats.obs_mean.numel(), stats.action_mean.numel())
        if dims != (oracle.obs_dim, oracle.act_dim):
            raise ConfigError(
                "world_model",
                "oracle",
                f"the dataset's obs/action dims {dims} are not "
                f"{oracle.env_id}'s {(oracle.obs_dim, oracle.act_dim)}",
                "use the dataset of that env (or set env_id)",
            )
        batch = torch.Size([] if batch_size is None else _as_size(batch_size))
        ModelBasedEnvBase.__init__(self, oracle, device=device, batch_size=batch)
        self.precision = "fp32"
        self.termination_fn = None  # the simulator's own rule (MujocoOracle.step)
        self.penalty_coef, self.penalty_clip = 0.0, None
        self.reward_bounds = check_interval("reward_bounds", reward_bounds)
        self.penalty_over, self.member_choice = "all", "trajectory"
        self.carry_prev_action, self.chunk_size = carry_prev_action, None
        self.recurrent_states = {k: tuple(v) for k, v in (recurrent_states or {}).items()}
        low, high = default_clip_bounds(stats) if clip_bounds is None else clip_bounds
        for name, value in (("obs_low", low), ("obs_high", high)):
            bound = torch.as_tensor(value, dtype=torch.float32).expand(oracle.obs_dim).clone()
            self.register_buffer(name, bound)
        self.generator: torch.Generator | None = None
        self.start_states = None if start_states is None else self._start_pool(start_states)
        self._make_specs(action_bounds)

    @property
    def penalty_members(self) -> None:
        return None

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        do, da = self.model.obs_dim, self.model.act_dim
        obs = tensordict[K.OBSERVATION].reshape(-1, do)
        act = tensordict[K.ACTION].reshape(-1, da)
        reward, next_obs, terminated = self.model.step(obs, act)
        penalty, penalized = self.penalize(reward, torch.zeros_like(reward))
        member = tensordict[K.MODEL_INDEX].reshape(-1)
        out = (next_obs, reward, penalty, penalized, terminated, member)
        return self._step_output(tensordict, *out)


def make_oracle_env(
    dataset: OfflineDataset,
    *,
    batch_size: int,
    env_id: str | None = None,
    recurrent_states: Mapping[str, Sequence[int]] | None = None,
    action_bounds: tuple[float, float] | None = None,
    threads: int = 1,
    oracle: MujocoOracle | None = None,
    **options,
) -> OracleModelEnv:
    """:func:`~torchrl_maple.envs.make_model_env` with the simulator of ``env_id`` (default:
    the dataset's) as the model: start states from ``dataset``, ``batch_size`` rows a reset.

    ``**options``: ``reward_bounds``, ``clip_bounds``, ``carry_prev_action``, ``device``.
    """
    if not isinstance(dataset, OfflineDataset):
        raise TypeError(f"make_oracle_env needs an OfflineDataset, got {type(dataset).__name__}")
    env_id = env_id or dataset.env_id
    if oracle is None:
        if not env_id:
            raise ConfigError(
                "env_id",
                None,
                "the oracle needs the env it simulates and the dataset names none",
                "pass env_id=HalfCheetah-v5 (or Hopper-v5, Walker2d-v5)",
            )
        oracle = MujocoOracle(env_id, threads=threads)
    if action_bounds is None:
        from torchrl_maple.envs.factory import env_action_bounds

        action_bounds = env_action_bounds(oracle.env_id)
    return OracleModelEnv(
        oracle,
        stats=dataset.stats,
        start_states=dataset.data,
        batch_size=batch_size,
        recurrent_states=recurrent_states,
        action_bounds=action_bounds,
        **options,
    )
