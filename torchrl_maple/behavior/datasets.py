"""D4RL-style datasets from the shipped behaviour snapshots (Fu et al., 2020, Section 5).

``random``, ``medium`` and ``expert`` run one snapshot with stochastic actions; ``medium-expert``
concatenates a medium and an expert dataset (half of ``size`` each; D4RL concatenated two full
datasets); ``medium-replay`` concatenates the replay snapshots taken on the way to ``medium``, in
training order (a deviation: D4RL stored the SAC replay buffer itself).
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_maple import keys as K
from torchrl_maple.behavior.manifest import SNAPSHOT_DIR, load_manifest, snapshot_file
from torchrl_maple.behavior.policy import SnapshotPolicy
from torchrl_maple.data import OfflineDataset, collect_dataset, write_d4rl
from torchrl_maple.data.gym_utils import package_versions, resolve_gym_id
from torchrl_maple.errors import CheckpointError, ConfigError, UnknownNameError
from torchrl_maple.io import file_sha256

QUALITIES = ("random", "medium", "expert", "medium-expert", "medium-replay")


def concat_datasets(parts: list[TensorDict]) -> TensorDict:
    """Concatenate flat transition TensorDicts, renumbering ``episode`` so ids stay contiguous.

    Each part's last step must end a trajectory (``collect_dataset`` marks it a timeout), so no
    trajectory runs across parts.
    """
    if not parts:
        raise ValueError("concat_datasets needs at least one dataset")
    shifted, offset = [], 0
    for part in parts:
        part = part.clone()
        if not bool(part[K.NEXT_DONE][-1].all()):
            raise ValueError(
                "every part must end with a finished trajectory (done at its last step)"
            )
        episode = part[K.EPISODE] - part[K.EPISODE].min()
        part[K.EPISODE] = episode + offset
        offset += int(episode.max()) + 1
        shifted.append(part)
    return torch.cat(shifted, 0)


def check_collect_request(env_id: str, quality: str, size: int, root=SNAPSHOT_DIR) -> None:
    """Before collecting: ``env_id`` is a gymnasium id with shipped snapshots in ``root``,
    ``quality`` is known and ``size`` gives every part of the dataset at least one transition.

    Raises:
        UnknownNameError: an unknown env or quality, or an env without snapshots.
        ConfigError: a ``size`` too small for ``quality``.
    """
    if quality not in QUALITIES:
        raise UnknownNameError(
            "quality",
            quality,
            f"unknown quality; choose one of {list(QUALITIES)}",
            f"quality={QUALITIES[0]}",
        )
    if resolve_gym_id(env_id) != env_id:
        raise UnknownNameError("env", env_id, "not a gymnasium id", f"env={resolve_gym_id(env_id)}")
    manifest = load_manifest(root)
    if env_id not in manifest:
        raise UnknownNameError(
            "env",
            env_id,
            f"no behaviour snapshots for it in {root} (have: {sorted(manifest)}); every quality, "
            "random included, runs a snapshot",
            f"train them with recipes/behavior.py env={env_id} publish=true (or pass "
            "snapshot_root=DIR); for uniform-random actions use collect_dataset",
        )
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)):
        raise ConfigError("size", size, "must be an integer")
    parts = _plan(env_id, quality, max(int(size), 1), root)
    if size < len(parts):
        raise ConfigError(
            "size",
            size,
            f"quality {quality} collects {len(parts)} parts ({', '.join(n for n, _ in parts)}) "
            f"and needs at least {len(parts)} transitions",
            f"set size >= {len(parts)}",
        )
    for name, _ in parts:
        snapshot_file(env_id, name, root)


def _plan(env_id: str, quality: str, size: int, root) -> list[tuple[str, int]]:
    """(snapshot name, number of transitions) for each part of a dataset of ``quality``."""
    if quality in ("random", "medium", "expert"):
        return [(quality, size)]
    if quality == "medium-expert":
        return [("medium", size // 2), ("expert", size - size // 2)]
    if quality == "medium-replay":
        names = sorted(
            (n for n in load_manifest(root)[env_id]["snapshots"] if n.startswith("replay_")),
            key=lambda n: int(n.split("_")[1]),
        )
        if not names:
            raise UnknownNameError(
                "quality", quality, f"{env_id} has no replay snapshots in {root}"
            )
        sizes = [size // len(names) + (i < size % len(names)) for i in range(len(names))]
        return list(zip(names, sizes))
    raise ValueError(f"unknown quality {quality!r}; choose one of {QUALITIES}")


def collect_quality(
    env_id: str,
    quality: str,
    size: int = 200_000,
    *,
    seed: int = 0,
    path: str | os.PathLike | None = None,
    root=SNAPSHOT_DIR,
    progress: bool = True,
) -> OfflineDataset:
    """Collect a ``quality`` dataset of ``size`` transitions in ``env_id`` from shipped snapshots.

    Seeded (env resets and action noise). The metadata holds the behaviour return (mean, std over
    the finished episodes), the snapshots used (with their manifest entries), the seed, the
    collection speed (``steps_per_s``) and the package versions.
    """
    check_collect_request(env_id, quality, size, root)
    plan = _plan(env_id, quality, int(size), root)
    manifest = load_manifest(root)[env_id]
    parts, returns, t0 = [], [], time.perf_counter()
    for i, (name, n) in enumerate(plan):
        path_i = snapshot_file(env_id, name, root)
        _check_snapshot_sha(path_i, manifest["snapshots"][name])
        policy = SnapshotPolicy(path_i, seed=seed + 1_000 * i)
        ds = collect_dataset(
            env_id, n, seed=seed + 1_000 * i, policy=policy, behavior=name, progress=progress
        )
        parts.append(ds.data)
        returns += _episode_returns(ds.data)
    elapsed = time.perf_counter() - t0
    data = concat_datasets(parts) if len(parts) > 1 else parts[0]
    metadata = {
        "env_id": env_id,
        "quality": quality,
        "size": int(size),
        "seed": seed,
        "behavior_policy": "+".join(name for name, _ in plan),
        "behavior_return_mean": float(np.mean(returns)) if returns else None,
        "behavior_return_std": float(np.std(returns)) if returns else None,
        "behavior_episodes": len(returns),
        "snapshots": {name: manifest["snapshots"][name] for name, _ in plan},
        "medium_target_reached": manifest["medium_target_reached"],
        "steps_per_s": round(int(size) / elapsed, 1),
        "versions": package_versions(),
    }
    dataset = OfflineDataset(
        data=data, metadata=metadata, info={"dropped_last_steps": 0, "n_transitions": int(size)}
    )
    if path is not None:
        write_d4rl(path, data, metadata)
        dataset.path = str(path)
    return dataset


def _check_snapshot_sha(path, entry: dict) -> None:
    """A shipped snapshot must match the SHA-256 its manifest recorded."""
    want = entry.get("sha256")
    if want is not None and file_sha256(path) != want:
        raise CheckpointError(
            path,
            "behaviour snapshot's SHA-256 differs from its manifest (corrupted or replaced)",
            "restore it (git checkout) or publish the run again",
        )


def _episode_returns(data: TensorDict) -> list[float]:
    """Returns of the trajectories that ended by termination or the env's time limit."""
    rewards = data[K.NEXT_REWARD].reshape(-1)
    episode = data[K.EPISODE]
    ends = data[K.NEXT_DONE].reshape(-1).clone()
    ends[-1] = bool(data[K.NEXT_TERMINATED][-1])  # the last step is cut, not a real end
    totals = torch.zeros(int(episode.max()) + 1).index_add_(0, episode, rewards)
    return totals[episode[ends]].tolist()
