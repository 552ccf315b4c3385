"""``make_model_env``: the imagined MDP of MAPLE/MOPO from a world model and the offline data.

One call gives a complete TorchRL env (``reset()`` draws start states from the data,
``check_env_specs`` passes) whose penalty, termination rule and state bounds are fixed at
construction: nothing else changes them later.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping, Sequence

from torchrl_maple.data.d4rl_io import OfflineDataset
from torchrl_maple.envs.model_env import EnsembleModelEnv
from torchrl_maple.modules.dynamics import GaussianEnsemble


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
    if not isinstance(dataset, OfflineDataset):
        raise TypeError(
            f"make_model_env needs an OfflineDataset (read_d4rl / collect_dataset), "
            f"got {type(dataset).__name__}"
        )
    device = options.get("device", "cpu")
    if isinstance(world_model, (str, os.PathLike)):
        from torchrl_maple.trainers.world_model_io import load_world_model

        world_model = load_world_model(world_model, dataset, device=device)
    env_id = dataset.env_id
    if termination is None:
        if env_id is None:
            raise ValueError(
                "the dataset has no env_id in its metadata: pass termination= (a rule name "
                "such as 'hopper', an env id, or a callable)"
            )
        termination = env_id
    if action_bounds is None:
        action_bounds = env_action_bounds(env_id) if env_id else (-1.0, 1.0)
    return EnsembleModelEnv(
        world_model,
        stats=dataset.stats,
        start_states=dataset.data,
        batch_size=batch_size,
        recurrent_states=recurrent_states,
        termination=termination,
        action_bounds=action_bounds,
        **options,
    )
