"""Read and write D4RL-format HDF5 files as TensorDicts in TorchRL's layout.

A D4RL file holds flat arrays ``observations [N, do]``, ``actions [N, da]``, ``rewards [N]``,
``terminals [N]``, ``timeouts [N]``, optionally ``next_observations [N, do]``, ``infos/*`` and
``metadata/*``. MAPLE (App. B) needs whole trajectories: boundaries, the previous action and the
true next state at real terminals (TorchRL's own D4RL loader zeroes it).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_maple import keys as K
from torchrl_maple.data.errors import DatasetError
from torchrl_maple.data.gym_utils import env_dims, resolve_gym_id
from torchrl_maple.data.stats import DatasetStats, compute_stats
from torchrl_maple.io import check_path_type, to_strict_json

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")


@dataclass
class OfflineDataset:
    """An offline dataset: ``data`` is a flat TensorDict ``[N]`` of transitions.

    Keys of ``data``: ``observation``, ``action``, ``prev_action``, ``episode``, ``step_count``,
    ``("next", "observation" | "reward" | "terminated" | "truncated" | "done")``.
    ``info`` counts what reading changed (e.g. ``dropped_last_steps``).
    """

    data: TensorDict
    metadata: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    path: str | None = None

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def env_id(self) -> str | None:
        return self.metadata.get("env_id")

    @cached_property
    def stats(self) -> DatasetStats:
        return compute_stats(self.data)

    @property
    def observation_dim(self) -> int:
        return self.data[K.OBSERVATION].shape[-1]

    @property
    def action_dim(self) -> int:
        return self.data[K.ACTION].shape[-1]


# --------------------------------------------------------------------------- reading


def _open_arrays(path: Path) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict]:
    import h5py

    if not path.exists():
        raise DatasetError(path, None, "file not found", "pass the path of a local D4RL HDF5 file")
    if not path.is_file() or not h5py.is_hdf5(path):
        raise DatasetError(path, None, "not an HDF5 file", "pass a D4RL-format .hdf5 file")
    arrays, infos, metadata = {}, {}, {}
    try:
        with h5py.File(path, "r") as f:
            for key in REQUIRED_KEYS:
                if key not in f:
                    present = ", ".join(sorted(f.keys())) or "nothing"
                    raise DatasetError(
                        path,
                        key,
                        f"missing key (the file holds: {present})",
                        f"D4RL files need {', '.join(REQUIRED_KEYS)}",
                    )
                arrays[key] = np.asarray(f[key][()])
            if "next_observations" in f:
                arrays["next_observations"] = np.asarray(f["next_observations"][()])
            if "infos" in f and hasattr(f["infos"], "keys"):
                for name in f["infos"]:
                    item = f["infos"][name]
                    if hasattr(item, "shape") and item.dtype.kind in "fiub":
                        infos[name] = np.asarray(item[()])
            metadata = _read_metadata(f)
    except DatasetError:
        raise
    except (OSError, KeyError, TypeError) as err:
        raise DatasetError(path, None, f"unreadable HDF5 content ({err})") from None
    return arrays, infos, metadata


def _decode(value):
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, str) and value[:1] in "{[":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def _read_metadata(f) -> dict:
    metadata = {k: _decode(v) for k, v in f.attrs.items()}
    if "metadata" in f:
        group = f["metadata"]
        metadata.update({k: _decode(v) for k, v in group.attrs.items()})
        for name in group:
            if hasattr(group[name], "shape"):
                metadata[name] = _decode(group[name][()])
    # D4RL names some fields with a slash-free prefix, e.g. metadata/algorithm
    return metadata


FLAG_KEYS = ("terminals", "timeouts")


def _validate(path: Path, arrays: dict[str, np.ndarray], env_id: str | None) -> None:
    """Shapes, dtypes, lengths and finiteness *as float32* (what training sees) of every array,
    then the dims against ``env_id``'s spaces."""
    for key, arr in arrays.items():
        if arr.ndim == 0:
            raise DatasetError(path, key, "a scalar, not an array of one row per transition")
    n = len(arrays["observations"])
    if n == 0:
        raise DatasetError(path, "observations", "empty dataset (0 transitions)")
    for key, arr in arrays.items():
        if len(arr) != n:
            raise DatasetError(
                path,
                key,
                f"length {len(arr)} differs from observations' length {n}",
                "every D4RL array must have one row per transition",
            )
        _check_values(path, key, arr)
    _check_shapes(path, arrays)
    if env_id is None:
        return
    obs_dim, act_dim = env_dims(env_id)
    for key, want in (("observations", obs_dim), ("actions", act_dim)):
        got = arrays[key].shape[1]
        if got != want:
            raise DatasetError(
                path,
                key,
                f"dimension {got} does not match env {env_id!r} (expects {want})",
                "pass the env the data was collected in",
            )


def _check_values(path: Path, key: str, arr: np.ndarray) -> None:
    """Numbers only (flags: booleans or 0/1), finite once cast to float32."""
    if key in FLAG_KEYS:
        if arr.dtype.kind not in "biuf":
            raise DatasetError(
                path, key, f"flags stored as {arr.dtype} (not booleans or numbers)", "store 0/1"
            )
        if arr.dtype.kind != "b" and not np.isin(arr, (0, 1)).all():
            bad = np.unique(arr[~np.isin(arr, (0, 1))])[:5].tolist()
            raise DatasetError(path, key, f"flags must be 0 or 1, found {bad}", "store 0/1")
        return
    if arr.dtype.kind not in "biuf":
        raise DatasetError(path, key, f"not numeric (dtype {arr.dtype})", "store floats")
    with np.errstate(over="ignore", invalid="ignore"):  # overflow to inf is what we look for
        as_f32 = arr.astype(np.float32, copy=False)
    finite = np.isfinite(as_f32).reshape(len(arr), -1).all(axis=1)
    if not finite.all():
        bad = int(np.argmin(finite))
        raise DatasetError(
            path,
            key,
            f"NaN or inf values as float32 (first at row {bad}; float32 holds |x| < 3.4e38)",
            "clean or drop those transitions",
        )


def _check_shapes(path: Path, arrays: dict[str, np.ndarray]) -> None:
    for key in ("observations", "actions", "next_observations"):
        if key in arrays and arrays[key].ndim != 2:
            raise DatasetError(path, key, f"expected a 2-D array [N, dim], got {arrays[key].shape}")
    if "next_observations" in arrays:
        got, want = arrays["next_observations"].shape[1], arrays["observations"].shape[1]
        if got != want:
            raise DatasetError(
                path,
                "next_observations",
                f"width {got} differs from observations' width {want}",
                "next_observations must hold the next state of each row",
            )
    for key in ("rewards", *FLAG_KEYS):
        shape = arrays[key].shape
        if len(shape) > 2 or (len(shape) == 2 and shape[1] != 1):
            raise DatasetError(
                path, key, f"expected shape [N] or [N, 1], got {list(shape)}", "one value per row"
            )


def _trajectory_ends(arrays: dict[str, np.ndarray]) -> np.ndarray:
    """End of a trajectory at ``i``: terminal, timeout, a next-state mismatch, or the data end."""
    terminals = arrays["terminals"].reshape(-1).astype(bool)
    ends = terminals | arrays["timeouts"].reshape(-1).astype(bool)
    if "next_observations" in arrays:
        mismatch = (arrays["next_observations"][:-1] != arrays["observations"][1:]).any(axis=1)
        ends[:-1] |= mismatch
    ends[-1] = True
    return ends


def trajectory_columns(
    ends: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """From per-step trajectory ends: ``(starts, episode, step_count, prev_action)``.

    ``episode`` counts trajectories from 0, ``step_count`` is the index within a trajectory and
    ``prev_action`` the action before each step (zeros at a trajectory start).
    """
    starts = np.concatenate([[True], ends[:-1]])
    episode = (np.cumsum(starts) - 1).astype(np.int64)
    idx = np.arange(len(ends))
    step_count = (idx - np.maximum.accumulate(np.where(starts, idx, 0))).astype(np.int64)
    prev_action = np.concatenate([np.zeros_like(actions[:1]), actions[:-1]])
    prev_action[starts] = 0.0
    return starts, episode, step_count, prev_action


def _check_read_arguments(path, env_id) -> None:
    """``read_d4rl``'s arguments, by type, before the file is opened."""
    from torchrl_maple.errors import ArgumentTypeError

    check_path_type(path, "path", what="file path", fix="pass the path of a local D4RL HDF5 file")
    if env_id is not None and (not isinstance(env_id, str) or not env_id):
        raise ArgumentTypeError(
            "env_id",
            env_id,
            "must be a gymnasium env id or D4RL name (str) or None",
            "pass env_id='Hopper-v5', or None to skip the check",
        )


def read_d4rl(path: str | os.PathLike, env_id: str | None = None) -> OfflineDataset:
    """Read a local D4RL-format HDF5 file into an :class:`OfflineDataset`.

    Args:
        path: the ``.hdf5`` file.
        env_id: if given, observation and action dims are checked against this gymnasium env
            (D4RL names such as ``hopper-medium-v2`` resolve to their v5 env), and a file whose
            metadata names no env gets this one as its ``env_id``.

    Raises:
        DatasetError: naming the file, the key and the problem, for any bad input.

    Examples:
        >>> ds = read_d4rl("halfcheetah-random.hdf5")  # doctest: +SKIP
        >>> ds.data["next", "reward"].shape  # doctest: +SKIP
        torch.Size([5000, 1])
    """
    _check_read_arguments(path, env_id)
    path = Path(path)
    arrays, infos, metadata = _open_arrays(path)
    _validate(path, arrays, env_id)
    if env_id is not None and not metadata.get("env_id"):
        # the env a user names is the dataset's env for everything downstream (model env,
        # termination, scores) when the file itself names none
        metadata = {**metadata, "env_id": resolve_gym_id(env_id)}
    obs = arrays["observations"].astype(np.float32)
    n = len(obs)
    terminals = arrays["terminals"].reshape(-1).astype(bool)
    ends = _trajectory_ends(arrays)
    if "next_observations" in arrays:
        next_obs = arrays["next_observations"].astype(np.float32)
        keep = np.ones(n, dtype=bool)
    else:
        next_obs = np.concatenate([obs[1:], np.zeros_like(obs[:1])])
        keep = ~ends  # a trajectory's last step has no known next state
    actions = arrays["actions"].astype(np.float32)
    starts, episode, step_count, prev_action = trajectory_columns(ends, actions)
    # after dropping, the new last kept step of a trajectory ends it (truncated unless terminal)
    kept_ends = keep & (np.concatenate([~keep[1:] | starts[1:], [True]]))
    terminated = terminals & keep
    truncated = kept_ends & ~terminated
    td = TensorDict(
        {
            K.OBSERVATION: obs,
            K.ACTION: actions,
            K.PREV_ACTION: prev_action,
            K.EPISODE: episode,
            K.STEP_COUNT: step_count,
            K.NEXT: {
                K.OBSERVATION: next_obs,
                K.REWARD: arrays["rewards"].reshape(n, 1).astype(np.float32),
                K.TERMINATED: terminated.reshape(n, 1),
                K.TRUNCATED: truncated.reshape(n, 1),
                K.DONE: (terminated | truncated).reshape(n, 1),
            },
        },
        batch_size=[n],
    )
    for name, arr in infos.items():
        if len(arr) == n:
            td["infos", name] = torch.as_tensor(arr)
    td = td[torch.as_tensor(keep)]
    _renumber_episodes(td)
    info = {
        "dropped_last_steps": int((~keep).sum()),
        "n_transitions": td.shape[0],
        "has_next_observations": "next_observations" in arrays,
    }
    if td.shape[0] == 0:
        raise DatasetError(
            path,
            "observations",
            "no transition has a known next state",
            "write next_observations into the file",
        )
    return OfflineDataset(data=td, metadata=metadata, info=info, path=str(path))


def _renumber_episodes(td: TensorDict) -> None:
    """Make episode ids 0..T-1 after rows were dropped (an episode may vanish entirely)."""
    _, inverse = torch.unique_consecutive(td[K.EPISODE], return_inverse=True)
    td[K.EPISODE] = inverse


# --------------------------------------------------------------------------- writing


def _as_tensordict(data: TensorDict | OfflineDataset) -> TensorDict:
    return data.data if isinstance(data, OfflineDataset) else data


def write_d4rl(
    path: str | os.PathLike, data: TensorDict | OfflineDataset, metadata: dict | None = None
) -> Path:
    """Write transitions in D4RL's format (gzip), with ``next_observations`` and ``metadata/*``.

    The file is written to a temporary name and renamed, so a crash never leaves half a file.
    ``timeouts`` marks every trajectory end that is not a real terminal.
    """
    import h5py

    td = _as_tensordict(data)
    if metadata is None and isinstance(data, OfflineDataset):
        metadata = data.metadata
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")  # see io.remove_stale_tmp
    arrays = {
        "observations": td[K.OBSERVATION],
        "actions": td[K.ACTION],
        "next_observations": td[K.NEXT_OBSERVATION],
        "rewards": td[K.NEXT_REWARD].reshape(-1),
        "terminals": td[K.NEXT_TERMINATED].reshape(-1),
        "timeouts": td[K.NEXT_TRUNCATED].reshape(-1),
    }
    try:
        with h5py.File(tmp, "w") as f:
            _write_arrays(f, td, arrays, metadata)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _write_arrays(f, td: TensorDict, arrays: dict, metadata: dict | None) -> None:
    for key, value in arrays.items():
        f.create_dataset(key, data=value.cpu().numpy(), compression="gzip")
    if "infos" in td.keys():
        for name, value in td["infos"].items():
            f.create_dataset(f"infos/{name}", data=value.cpu().numpy(), compression="gzip")
    group = f.create_group("metadata")
    for name, value in (metadata or {}).items():
        if not isinstance(value, (str, int, float, bool)):
            value = json.dumps(to_strict_json(value), allow_nan=False)
        group.create_dataset(name, data=value)
