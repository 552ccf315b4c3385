"""Deployment evaluation in the real environment (paper Sec. 6, reference-notes §4).

The adaptable policy is deployed as in the paper: recurrent state and previous action zero at
reset and carried from step to step, deterministic actions ``tanh(mean)``; N episodes run side
by side (a gymnasium vector env) and the policy is called once per step for all of them. The
score is the mean undiscounted return and, where D4RL has reference returns for the env family,
the normalized score ``100 (R - R_random) / (R_expert - R_random)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_maple import keys as K
from torchrl_maple.data import normalized_score, resolve_gym_id


def safe_normalized_score(value: float, env_id: str) -> float | None:
    """D4RL normalized score, or ``None`` for env families without reference returns."""
    try:
        return float(normalized_score(value, env_id))
    except KeyError:
        return None


@torch.no_grad()
def evaluate_policy(
    policy,
    env_id: str,
    *,
    episodes: int = 10,
    seed: int = 0,
    hidden_shapes: Mapping[str, Sequence[int]] | None = None,
    max_steps: int | None = None,
    deterministic: bool = True,
) -> dict:
    """Run ``policy`` for ``episodes`` episodes of ``env_id`` (seeds ``seed .. seed + N - 1``).

    Args:
        policy: a TensorDict module reading ``observation`` (and ``prev_action``, the recurrent
            states named in ``hidden_shapes``, ``is_init``) and writing ``action`` and
            ``("next", hidden_key)``.
        env_id: a gymnasium id (dataset names such as ``halfcheetah-random-v5`` resolve).
        hidden_shapes: ``{hidden_key: shape}`` of the recurrent states (zero at reset).
        max_steps: cut episodes after this many steps (default: the env's time limit).
        deterministic: ``tanh(mean)`` actions (the paper) or samples.

    Returns:
        ``{"returns": [N], "lengths": [N], "return": mean, "return_std": std,
        "normalized_score": mean score or None}``.

    Examples:
        >>> from torchrl_maple.modules import make_actor
        >>> out = evaluate_policy(make_actor(3, 1, context_dim=None, action_low=-2.0,
        ...                                  action_high=2.0), "Pendulum-v1", episodes=2)
        >>> len(out["returns"])
        2
    """
    import gymnasium as gym

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    gym_id = resolve_gym_id(env_id)
    envs = gym.make_vec(gym_id, num_envs=episodes, vectorization_mode="sync")
    try:
        obs, _ = envs.reset(seed=[seed + i for i in range(episodes)])
        act_dim = envs.single_action_space.shape[0]
        limit = max_steps if max_steps is not None else _time_limit(envs)
        state = TensorDict(
            {key: torch.zeros(episodes, *shape) for key, shape in (hidden_shapes or {}).items()},
            [episodes],
        )
        state[K.PREV_ACTION] = torch.zeros(episodes, act_dim)
        is_init = torch.ones(episodes, 1, dtype=torch.bool)
        alive = np.ones(episodes, bool)
        returns, lengths = np.zeros(episodes), np.zeros(episodes, int)
        mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        t = 0
        while alive.any() and (limit is None or t < limit):
            td = state.clone(False)
            td[K.OBSERVATION] = torch.as_tensor(obs, dtype=torch.float32)
            td[K.IS_INIT] = is_init
            with set_exploration_type(mode):
                policy(td)
            action = td[K.ACTION]
            obs, reward, terminated, truncated, _ = envs.step(action.numpy().astype(np.float64))
            returns += np.where(alive, reward, 0.0)
            lengths += alive
            alive &= ~(terminated | truncated)
            for key in hidden_shapes or {}:
                state[key] = td[K.NEXT, key]
            state[K.PREV_ACTION] = action
            is_init = torch.zeros_like(is_init)
            t += 1
    finally:
        envs.close()
    mean = float(returns.mean())
    return {
        "returns": returns.tolist(),
        "lengths": lengths.tolist(),
        "return": mean,
        "return_std": float(returns.std()),
        "normalized_score": safe_normalized_score(mean, env_id),
    }


def _time_limit(envs) -> int | None:
    spec = getattr(envs, "spec", None)
    steps = getattr(spec, "max_episode_steps", None) if spec is not None else None
    return None if steps is None else int(steps) + 1
