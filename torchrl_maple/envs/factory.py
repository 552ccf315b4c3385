"""``make_model_env``: the imagined MDP of MAPLE/MOPO from a world model and the offline data.

One call gives a complete TorchRL env (``reset()`` draws start states from the data,
``check_env_specs`` passes) whose penalty, termination rule and state bounds are fixed at
construction: nothing else changes them later.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Mapping, Sequence

import numpy as np

from torchrl_maple.data.d4rl_io import OfflineDataset
from torchrl_maple.envs.model_env import EnsembleModelEnv
from torchrl_maple.errors import ArgumentTypeError, ConfigError
from torchrl_maple.world_model.gaussian import GaussianEnsemble


@functools.lru_cache(maxsize=64)
def env_action_bounds(name: str) -> tuple[float, float]:
    """``(low, high)`` of the gymnasium env standing for ``name`` (a dataset or env id)."""
    import gymnasium as gym

    from torchrl_maple.data import resolve_gym_id

    env = gym.make(resolve_gym_id(name))
    try:
        low, high = env.action_space.low, env.action_space.high
    finally:
        env.close()
    return float(low.min()), float(high.max())


MAX_BATCH_SIZE = 2_000_000
"""Most start states per rollout (40x the paper's 50,000): more would allocate gigabytes."""


def _check_arguments(world_model, dataset, batch_size, recurrent_states, action_bounds) -> None:
    """``make_model_env``'s arguments, before any file is read or memory allocated."""
    if not isinstance(world_model, (GaussianEnsemble, str, os.PathLike)):
        raise ArgumentTypeError(
            "world_model",
            type(world_model).__name__,
            "must be a GaussianEnsemble or a path",
            "pass a trained ensemble or the file save_world_model wrote",
        )
    if not isinstance(dataset, OfflineDataset):
        raise ArgumentTypeError(
            "dataset",
            type(dataset).__name__,
            "make_model_env needs an OfflineDataset",
            "pass read_d4rl(PATH) or collect_dataset(...)",
        )
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)):
        raise ArgumentTypeError(
            "batch_size", batch_size, "must be an integer", "pass batch_size=50000 (the paper's)"
        )
    if not 1 <= batch_size <= MAX_BATCH_SIZE:
        raise ConfigError(
            "batch_size",
            int(batch_size),
            f"must be in [1, {MAX_BATCH_SIZE:,}]",
            "pass batch_size=50000 (the paper's)",
        )
    if recurrent_states is not None and not (
        isinstance(recurrent_states, Mapping)
        and all(
            isinstance(k, (str, tuple))
            and isinstance(v, Sequence)
            and all(isinstance(d, int) and d >= 0 for d in v)
            for k, v in recurrent_states.items()
        )
    ):
        raise ConfigError(
            "recurrent_states",
            recurrent_states,
            "must map keys to shapes",
            "pass {'policy_hidden': (1, 128)} or None",
        )
    if action_bounds is not None:
        ok = isinstance(action_bounds, Sequence) and len(action_bounds) == 2
        low, high = action_bounds if ok else (None, None)
        if not ok or not all(isinstance(b, (int, float)) and math.isfinite(b) for b in (low, high)):
            raise ConfigError(
                "action_bounds",
                action_bounds,
                "must be two finite numbers (low, high)",
                "pass (-1.0, 1.0) or None (the env's)",
            )
        if low >= high:
            raise ConfigError("action_bounds", action_bounds, "low >= high", "pass low < high")


def make_model_env(
    world_model: GaussianEnsemble | str | os.PathLike,
    dataset: OfflineDataset,
    *,
    batch_size: int,
    recurrent_states: Mapping[str, Sequence[int]] | None = None,
    termination=None,
    action_bounds: tuple[float, float] | None = None,
    **options,
) -> EnsembleModelEnv:
    """The model env of ``world_model`` (a :class:`GaussianEnsemble` or a file written by
    ``save_world_model``) over ``dataset``'s start states, ``batch_size`` rows per rollout.

    Args:
        world_model: the ensemble, or the path of a saved world model (checked against the
            dataset's dims).
        dataset: the offline data (:func:`~torchrl_maple.data.read_d4rl`): start states,
            their previous actions, and the state bounds.
        batch_size: start states per ``reset()`` (MAPLE: 50,000).
        recurrent_states: ``{key: shape}`` stored per start state (zero until
            ``env.set_start_states``), e.g. ``{"policy_hidden": (1, 128)}``.
        termination: a rule name, env id or callable; default: the dataset's ``env_id``.
        action_bounds: default: the action space of the dataset's env (else ``(-1, 1)``).
        **options: the other :class:`EnsembleModelEnv` arguments (``penalty_coef``,
            ``penalty_clip``, ``reward_bounds``, ``penalty_over``, ``member_choice``,
            ``clip_bounds``, ``chunk_size``, ``device``).

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_maple.data import collect_dataset
        >>> ds = collect_dataset("Pendulum-v1", 300, progress=False)
        >>> model = GaussianEnsemble(3, 1, num_members=3, hidden=16, layers=2, stats=ds.stats)
        >>> env = make_model_env(model, ds, batch_size=8, termination="none")
        >>> check_env_specs(env)
        >>> env.action_spec.space.high.max().item()
        2.0
    """
    _check_arguments(world_model, dataset, batch_size, recurrent_states, action_bounds)
    device = options.get("device", "cpu")
    if isinstance(world_model, (str, os.PathLike)):
        from torchrl_maple.world_model.file_format import load_world_model

        world_model = load_world_model(world_model, dataset, device=device)
    env_id = dataset.env_id
    if termination is None:
        if env_id is None:
            raise ConfigError(
                "termination",
                None,
                "the dataset has no env_id in its metadata",
                "pass termination= (a rule name such as 'hopper', an env id, or a callable)",
            )
        termination = env_id
    if action_bounds is None:
        action_bounds = env_action_bounds(env_id) if env_id else (-1.0, 1.0)
    return EnsembleModelEnv(
        world_model,
        stats=dataset.stats,
        start_states=dataset.data,
        batch_size=int(batch_size),
        recurrent_states=recurrent_states,
        termination=termination,
        action_bounds=action_bounds,
        **options,
    )
