"""Collect D4RL-style datasets in real gymnasium environments (MuJoCo v5 and others).

A policy maps a NumPy observation to an action; with none, actions are drawn uniformly from the
action space (D4RL's ``random`` datasets were made by a randomly initialised policy instead).
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from torchrl_maple import keys as K
from torchrl_maple.data.d4rl_io import OfflineDataset, trajectory_columns, write_d4rl
from torchrl_maple.data.gym_utils import package_versions

Policy = Callable[[np.ndarray], np.ndarray]


def collect_dataset(
    env_id: str,
    n_transitions: int,
    *,
    seed: int = 0,
    policy: Policy | None = None,
    behavior: str = "random",
    path: str | os.PathLike | None = None,
    extra_metadata: dict | None = None,
    progress: bool = True,
) -> OfflineDataset:
    """Run ``policy`` (uniform random by default) for ``n_transitions`` steps in ``env_id``.

    Episodes end by termination or by the env's time limit (``timeouts``); the last collected
    step is marked as a timeout. Seeded: the same arguments give the same data.

    Args:
        env_id: a gymnasium id with a continuous (Box) action space, e.g. ``"HalfCheetah-v5"``.
        n_transitions: how many steps to record (>= 1).
        seed: seeds the env resets and the random actions.
        policy: ``obs -> action``; actions are clipped to the action space.
        behavior: a name for the behaviour policy, written into the metadata.
        path: if given, the dataset is also written there in D4RL's format.

    Examples:
        >>> ds = collect_dataset("Pendulum-v1", 400, seed=0, progress=False)
        >>> ds.data["observation"].shape
        torch.Size([400, 3])
    """
    import gymnasium as gym

    if int(n_transitions) < 1:
        raise ValueError(f"n_transitions must be >= 1, got {n_transitions}")
    env = gym.make(env_id)
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(
            f"{env_id} has a {type(env.action_space).__name__} action space; "
            "collect_dataset needs a continuous (Box) one"
        )
    env.action_space.seed(seed)
    low, high = env.action_space.low, env.action_space.high
    n = int(n_transitions)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    buf = {
        "obs": np.zeros((n, obs_dim), np.float32),
        "next_obs": np.zeros((n, obs_dim), np.float32),
        "act": np.zeros((n, act_dim), np.float32),
        "rew": np.zeros(n, np.float32),
        "term": np.zeros(n, bool),
        "trunc": np.zeros(n, bool),
    }
    obs, _ = env.reset(seed=seed)
    episode_returns, current = [], 0.0
    for i in tqdm(range(n), desc=f"collect {env_id}", disable=not progress, mininterval=1.0):
        action = env.action_space.sample() if policy is None else policy(obs)
        action = np.clip(np.asarray(action, dtype=np.float32), low, high)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        buf["obs"][i], buf["act"][i], buf["next_obs"][i] = obs, action, next_obs
        buf["rew"][i], buf["term"][i], buf["trunc"][i] = reward, terminated, truncated
        current += float(reward)
        if terminated or truncated:
            episode_returns.append(current)
            current = 0.0
            obs, _ = env.reset()
        else:
            obs = next_obs
    env.close()
    buf["trunc"][-1] |= not buf["term"][-1]
    metadata = {
        "env_id": env_id,
        "behavior_policy": behavior,
        "seed": seed,
        "size": n,
        "behavior_return_mean": float(np.mean(episode_returns)) if episode_returns else None,
        "behavior_return_std": float(np.std(episode_returns)) if episode_returns else None,
        "behavior_episodes": len(episode_returns),
        "versions": package_versions(),
        **(extra_metadata or {}),
    }
    dataset = OfflineDataset(
        data=_to_tensordict(buf),
        metadata=metadata,
        info={"dropped_last_steps": 0, "n_transitions": n},
    )
    if path is not None:
        write_d4rl(path, dataset, metadata)
        dataset.path = str(path)
    return dataset


def _to_tensordict(buf: dict[str, np.ndarray]) -> TensorDict:
    n = len(buf["obs"])
    ends = buf["term"] | buf["trunc"]
    _, episode, step_count, prev_action = trajectory_columns(ends, buf["act"])
    col = lambda x: torch.as_tensor(x).reshape(n, 1)  # noqa: E731
    return TensorDict(
        {
            K.OBSERVATION: buf["obs"],
            K.ACTION: buf["act"],
            K.PREV_ACTION: prev_action,
            K.EPISODE: episode,
            K.STEP_COUNT: step_count,
            K.NEXT: {
                K.OBSERVATION: buf["next_obs"],
                K.REWARD: col(buf["rew"]),
                K.TERMINATED: col(buf["term"]),
                K.TRUNCATED: col(buf["trunc"]),
                K.DONE: col(ends),
            },
        },
        batch_size=[n],
    )
