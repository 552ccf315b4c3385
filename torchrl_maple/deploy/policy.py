"""Deploy a trained policy: load it, act with it, roll it out in TorchRL (paper Sec. 4.2, 6).

At deployment MAPLE's adaptable policy reads the history: each step the context extractor
``phi_p`` takes ``(s_t, a_{t-1})`` and its recurrent state, gives ``z_t``, and the actor acts on
``(s_t, z_t)``; the recurrent state and the previous action start at zero and are carried from
step to step. :class:`DeployedPolicy` keeps that state itself, so a user writes::

    policy = load_policy("outputs/maple/maple/RUN")
    policy.reset()
    action = policy.act(observation)          # numpy in, numpy out, tanh(mean) by default

and ``policy.module`` is the same policy as a TensorDict module for TorchRL rollouts
(``policy.make_env()`` adds the recurrent-state and previous-action primers to a TorchRL env).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Unbounded
from torchrl.envs import Compose, DoubleToFloat, InitTracker, TensorDictPrimer, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_maple import keys as K
from torchrl_maple.algorithms import algorithm_names
from torchrl_maple.deploy.spec import PolicyCheckpoint, PolicyLoadError, PolicySpec, read_checkpoint
from torchrl_maple.errors import ConfigError, ObservationError, UnknownNameError
from torchrl_maple.modules import ContextExtractor, make_actor


class _Identity(nn.Module):
    def forward(self, action: torch.Tensor) -> torch.Tensor:
        return action


def build_policy_modules(spec: PolicySpec) -> tuple[ContextExtractor | None, nn.Module]:
    """``(phi_p or None, actor)`` of the shapes in ``spec`` (fresh weights)."""
    actor = make_actor(
        spec.observation_dim,
        spec.action_dim,
        context_dim=spec.context_dim,
        hidden=list(spec.actor_hidden),
        action_low=torch.tensor(spec.action_low),
        action_high=torch.tensor(spec.action_high),
        log_std_head=spec.log_std_head,
    )
    extractor = None
    if spec.recurrent:
        extractor = ContextExtractor(
            spec.observation_dim,
            spec.action_dim,
            hidden_size=int(spec.hidden_size),
            context_dim=int(spec.context_dim),
        )
    return extractor, actor


def _load(module: nn.Module, state: dict, what: str, ckpt: PolicyCheckpoint) -> None:
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        spec = ckpt.spec
        raise PolicyLoadError(
            f"checkpoint {ckpt.path!r} does not fit the {what} its config describes "
            f"({spec.algo}: observation {spec.observation_dim}, action {spec.action_dim}, "
            f"actor {spec.actor_hidden}, context {spec.context_dim}, GRU {spec.hidden_size}, "
            f"env {spec.env_id}); was it trained on another env or with other widths? {err}"
        ) from None


def check_observation(observation, dim: int, batch: int | None = None) -> tuple[torch.Tensor, bool]:
    """``(obs [N, dim] float32, single)`` for an observation ``[dim]`` or ``[N, dim]``.

    Args:
        observation: array-like or tensor of finite numbers.
        dim: the policy's observation size.
        batch: the ``N`` the policy's recurrent state was started with (``None``: not started).

    Raises:
        ObservationError: not numbers (string, object, ragged), a shape other than ``[dim]`` /
            ``[N >= 1, dim]``, NaN or inf entries, or ``N`` other than ``batch``.
    """
    expected = f"[{dim}] or [N, {dim}] (N >= 1) of finite numbers"
    if isinstance(observation, torch.Tensor):
        observation = observation.detach().cpu().numpy()
    if observation is None or isinstance(observation, (str, bytes, dict)):
        raise _refuse(type(observation).__name__, "not an array", expected)
    try:
        array = np.asarray(observation)
    except (ValueError, TypeError):  # ragged nested lists
        raise _refuse("ragged sequence", "rows of unequal length", expected) from None
    desc = f"{array.dtype} array of shape {tuple(array.shape)}"
    if array.dtype.kind not in "biuf":
        raise _refuse(desc, "must be numbers", expected)
    if array.size == 0 and array.ndim in (1, 2):
        raise _refuse(desc, "empty (no observation in it)", expected)
    if array.ndim not in (1, 2) or array.shape[-1] != dim:
        raise _refuse(desc, "wrong shape", expected)
    with np.errstate(over="ignore"):
        array = array.astype(np.float32)  # values past float32's range become inf: refused
    if not np.isfinite(array).all():
        problem = f"{int((~np.isfinite(array)).sum())} NaN or inf entries (in float32)"
        raise _refuse(desc, problem, expected)
    single = array.ndim == 1
    n = 1 if single else int(array.shape[0])
    if batch is not None and n != batch:
        raise ObservationError(
            "observation",
            desc,
            f"{n} observations after {batch} without reset() (the recurrent state holds {batch})",
            f"pass {batch} observations, or call reset() to start {n} new episodes",
        )
    obs = torch.from_numpy(array)
    return (obs.unsqueeze(0) if single else obs), single


def _refuse(value: str, problem: str, expected: str) -> ObservationError:
    return ObservationError(
        "observation",
        value,
        f"{problem}; observation must be {expected}",
        "pass one observation [obs_dim] or a batch [N, obs_dim] with no NaN or inf",
    )


class DeployedPolicy:
    """A policy that carries its own recurrent state and previous action.

    Args:
        actor: the probabilistic actor (reads ``observation`` and, if recurrent, ``context``).
        extractor: MAPLE's ``phi_p`` (``None`` for a memoryless policy such as MOPO's).
        spec: its :class:`PolicySpec`.

    Attributes:
        module: a TensorDict module reading ``observation``, ``prev_action``, ``is_init`` and
            ``policy_hidden`` and writing ``action``, ``("next", "policy_hidden")`` and
            ``("next", "prev_action")``; use it in TorchRL rollouts with :meth:`make_env`.
    """

    def __init__(self, actor: nn.Module, extractor: ContextExtractor | None, spec: PolicySpec):
        self.actor, self.extractor, self.spec = actor, extractor, spec
        carry = TensorDictModule(_Identity(), [K.ACTION], [(K.NEXT, K.PREV_ACTION)])
        parts = [extractor, actor] if extractor is not None else [actor]
        self.module = TensorDictSequential(*parts, carry).eval()
        self.hidden_key = extractor.hidden_key if extractor is not None else None
        self._state: TensorDict | None = None

    @property
    def hidden_shape(self) -> tuple[int, ...] | None:
        return None if self.extractor is None else self.extractor.hidden_shape

    def reset(self) -> None:
        """Zero the recurrent state and the previous action (a new episode)."""
        self._state = None

    def _initial_state(self, n: int) -> TensorDict:
        state = TensorDict(
            {
                K.PREV_ACTION: torch.zeros(n, self.spec.action_dim),
                K.IS_INIT: torch.ones(n, 1, dtype=torch.bool),
            },
            [n],
        )
        if self.hidden_key is not None:
            state[self.hidden_key] = torch.zeros(n, *self.hidden_shape)
        return state

    @torch.no_grad()
    def act(self, observation, deterministic: bool = True) -> np.ndarray:
        """The action for ``observation`` (``[obs_dim]`` or a batch ``[N, obs_dim]``).

        Deterministic ``tanh(mean)`` actions by default (the paper's deployment);
        ``deterministic=False`` samples. The state advances by one step per call; a batch of
        ``N`` observations steps ``N`` independent episodes, and ``N`` must stay the same until
        :meth:`reset`.

        Raises:
            ObservationError: ``observation`` is not finite numbers of shape ``[obs_dim]`` or
                ``[N, obs_dim]`` (``N >= 1``, the current batch once started); nothing is
                computed and the recurrent state and previous action stay as they were.
        """
        if not isinstance(deterministic, (bool, np.bool_)):
            raise ConfigError(
                "deterministic", deterministic, "must be True or False", "pass a bool"
            )
        obs, single = self._checked_observation(observation)
        if self._state is None:
            self._state = self._initial_state(obs.shape[0])
        td = self._state.clone(False)
        td[K.OBSERVATION] = obs
        mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        with set_exploration_type(mode):
            self.module(td)
        action = td[K.ACTION]
        self._state[K.PREV_ACTION] = action
        self._state[K.IS_INIT] = torch.zeros_like(self._state[K.IS_INIT])
        if self.hidden_key is not None:
            self._state[self.hidden_key] = td[K.NEXT, self.hidden_key]
        out = action.numpy()
        return out[0] if single else out

    def _checked_observation(self, observation) -> tuple[torch.Tensor, bool]:
        started = None if self._state is None else int(self._state.batch_size[0])
        return check_observation(observation, self.spec.observation_dim, started)

    def primers(self) -> Compose:
        """The transforms a TorchRL env needs for :attr:`module`: ``is_init`` and zero states."""
        return Compose(*self._primer_list())

    def _primer_list(self) -> list:
        specs = {K.PREV_ACTION: Unbounded((self.spec.action_dim,))}
        if self.hidden_key is not None:
            specs[self.hidden_key] = Unbounded(self.hidden_shape)
        return [InitTracker(), TensorDictPrimer(**specs)]

    def make_env(self, env_id: str | None = None, perturb=None, **kwargs) -> TransformedEnv:
        """A TorchRL env (default: the training env) where :attr:`module` acts, optionally with
        changed dynamics (``perturb="gravity:0.5"``, :mod:`torchrl_maple.envs.perturb`);
        float64 MuJoCo observations are cast to float32 (``DoubleToFloat``)."""
        from torchrl_maple.envs.perturb import PerturbedGymEnv

        env_id = env_id or self.spec.env_id
        if env_id is None:
            raise ConfigError("env_id", None, "the policy does not know its env", "pass env_id=")
        base = PerturbedGymEnv(env_id, perturb=perturb, **kwargs)
        return TransformedEnv(base, Compose(DoubleToFloat(), *self._primer_list()))

    def __repr__(self) -> str:
        s = self.spec
        return (
            f"DeployedPolicy({s.algo}, env={s.env_id}, obs={s.observation_dim}, "
            f"act={s.action_dim}, context={s.context_dim})"
        )


def policy_from_checkpoint(ckpt: PolicyCheckpoint) -> DeployedPolicy:
    """Rebuild the networks of ``ckpt.spec`` and load the weights (clear error on mismatch)."""
    if ckpt.actor is not None:  # the reader rebuilt its own (memoryless) actor
        policy = DeployedPolicy(ckpt.actor, None, ckpt.spec)
        policy.source, policy.run_dir = ckpt.path, ckpt.run_dir
        return policy
    extractor, actor = build_policy_modules(ckpt.spec)
    _load(actor, ckpt.actor_state, "actor", ckpt)
    if extractor is not None:
        if ckpt.extractor_state is None:
            raise PolicyLoadError(f"{ckpt.path!r} has no context extractor weights")
        _load(extractor, ckpt.extractor_state, "context extractor", ckpt)
    policy = DeployedPolicy(actor, extractor, ckpt.spec)
    policy.source, policy.run_dir = ckpt.path, ckpt.run_dir
    return policy


def load_policy(path, *, env_id: str | None = None) -> DeployedPolicy:
    """Load a run directory or a checkpoint file as a :class:`DeployedPolicy`.

    Args:
        path: a run directory of ``recipes/maple.py`` (any algo: MAPLE, MAPLE-200, MOPO) or a
            checkpoint file; other formats through
            :func:`~torchrl_maple.deploy.register_policy_reader`.
        env_id: the env the policy was trained on, needed only when the checkpoint does not
            say (a custom trainer without a run config).

    The networks are rebuilt from the saved config and checked against the weights; a
    checkpoint of another shape raises :class:`PolicyLoadError`.
    """
    check_run_algorithm(path)
    return policy_from_checkpoint(read_checkpoint(path, env_id=env_id))


def check_run_algorithm(path) -> str | None:
    """The module that registers the run's algorithm when it is not built in (the run's
    ``.hydra/config.yaml`` names it, ``algo.module``), or ``None``. Loading never imports it:
    a file on disk must not choose code to run, so an algorithm that is not registered yet is
    refused with the import that registers it."""
    import yaml

    if not isinstance(path, (str, os.PathLike)):
        return None  # load_policy's own check names the argument
    path = Path(path)
    run = path if path.is_dir() else path.parent.parent  # <run>/checkpoints/<file>
    config = run / ".hydra" / "config.yaml"
    try:
        algo = (yaml.safe_load(config.read_text()) or {}).get("algo") or {}
    except (OSError, yaml.YAMLError, AttributeError):
        return None
    module = algo.get("module") if isinstance(algo, dict) else None
    name = algo.get("name") if isinstance(algo, dict) else None
    if module and name not in algorithm_names():
        raise UnknownNameError(
            "algo",
            name,
            f"is not a registered algorithm (the run {run} names its module {module!r}, which "
            "loading never imports)",
            f"import {module} (it registers {name!r}) before load_policy",
        )
    return module
