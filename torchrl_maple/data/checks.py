"""Checks of a dataset before a run uses it: its size, its fit to the env, where it comes from.

* :func:`check_dataset_size` -- enough transitions for a world model's holdout and training;
* :func:`check_dataset_env` -- the dataset against the env it will be deployed in: observation,
  next-observation and action dims, the reward's shape, actions inside the action box (with a
  tolerance), and the env id of the dataset's metadata (a mismatch is an error unless
  ``allow_env_mismatch``);
* :func:`dataset_plan` -- where the dataset is read from and whether it must be generated first;
* :func:`check_env_id`, :func:`check_dataset_config` -- a config's env ids (registered gymnasium
  ids or aliases) and the ``dataset`` group's path and env ids, before anything is read.

All raise :class:`~torchrl_maple.errors.ConfigError` or
:class:`~torchrl_maple.errors.DatasetError` naming the entry and the fix.
"""

from __future__ import annotations

import os

import numpy as np

from torchrl_maple import keys as K
from torchrl_maple.data.gym_utils import resolve_gym_id
from torchrl_maple.errors import ConfigError, DatasetError, UnknownNameError

MIN_TRANSITIONS = 5
"""Fewest transitions a world model trains on: a holdout of ``int(0.2 N) >= 1`` plus training."""


def check_dataset_size(
    n_transitions: int, *, holdout_size: int | None = None, path: object = "dataset"
) -> None:
    """A world model needs a holdout (``holdout_size``, default ``min(0.2 N, 1000)``) and at
    least one training transition; else a "dataset too small" :class:`DatasetError`."""
    n_hold = min(int(0.2 * n_transitions), 1000) if holdout_size is None else int(holdout_size)
    if n_transitions < MIN_TRANSITIONS or not 1 <= n_hold < n_transitions:
        need = max(MIN_TRANSITIONS, n_hold + 1)
        raise DatasetError(
            path,
            None,
            f"dataset too small: {n_transitions} transitions, a world model needs at least "
            f"{need} (a holdout of {max(n_hold, 1)} plus training data)",
            "use a larger dataset (or a smaller world_model.holdout_size)",
        )


def check_dataset_env(
    dataset,
    env_id: str,
    *,
    allow_env_mismatch: bool = False,
    action_tolerance: float = 0.01,
) -> None:
    """The dataset fits ``env_id``: dims, reward shape, actions within the action box (by
    ``action_tolerance`` of its half-width) and the metadata's env id."""
    import gymnasium as gym

    where = dataset.path or "dataset"
    env = gym.make(resolve_gym_id(env_id))
    try:
        obs_dim = int(np.prod(env.observation_space.shape))
        low, high = env.action_space.low, env.action_space.high
    finally:
        env.close()
    data = dataset.data
    for key, name, want in (
        (K.OBSERVATION, "observations", obs_dim),
        (K.NEXT_OBSERVATION, "next_observations", obs_dim),
        (K.ACTION, "actions", low.shape[0]),
    ):
        got = data[key].shape[-1]
        if data[key].dim() != 2 or got != want:
            raise DatasetError(
                where,
                name,
                f"dimension {got} does not match env {env_id!r} (expects {want})",
                "pass the env the data was collected in (env_id=...)",
            )
    if tuple(data[K.NEXT_REWARD].shape) != (len(dataset), 1):
        raise DatasetError(where, "rewards", f"shape {tuple(data[K.NEXT_REWARD].shape)}, not [N]")
    _check_metadata_env(dataset, env_id, allow_env_mismatch)
    _check_action_bounds(where, data[K.ACTION].numpy(), low, high, env_id, action_tolerance)


def _check_metadata_env(dataset, env_id: str, allow: bool) -> None:
    meta = dataset.metadata.get("env_id")
    if meta is None or allow:
        return

    def canonical(name: str) -> str:
        try:
            return resolve_gym_id(str(name))
        except KeyError:
            return str(name).lower()

    if canonical(meta) != canonical(env_id):
        raise ConfigError(
            "env_id",
            env_id,
            f"the dataset {dataset.path or ''} was collected in {meta!r} (its metadata)",
            f"set env_id={meta} or leave it null; allow_env_mismatch=true uses {env_id} anyway",
        )


def _check_action_bounds(where, actions, low, high, env_id, tolerance) -> None:
    slack = tolerance * np.maximum((high - low) / 2.0, 1e-6)
    outside = (actions < low - slack) | (actions > high + slack)
    if outside.any():
        row, dim = (int(i) for i in np.argwhere(outside)[0])
        raise DatasetError(
            where,
            "actions",
            f"action {actions[row, dim]:.4g} at row {row}, dim {dim} is outside env "
            f"{env_id!r}'s bounds [{low[dim]:.4g}, {high[dim]:.4g}] "
            f"({int(outside.any(1).sum())} rows outside)",
            "pass the env the data was collected in, or clip/rescale the actions",
        )


def dataset_plan(
    path, *, generate: bool = False, generate_env: str | None = None, default_dir=None, size=None
) -> tuple[str, bool]:
    """Where the dataset is read from and whether it must be generated there first.

    Generating needs an explicit option and never writes over a name the user gave: with
    ``path`` given, the file is read if it exists (``generate`` then is an error: it would
    overwrite it) and collected only with ``generate=True`` and ``generate_env``; without
    ``path``, ``generate_env`` collects into ``default_dir`` under a generated name.
    Returns ``(path, generate_first)``.
    """
    if path is None:
        if generate_env is None:
            raise ConfigError(
                "dataset.path",
                None,
                "no dataset given",
                "set dataset.path=FILE (a D4RL-format HDF5), or dataset.generate_env=ENV to "
                "collect uniform-random data into the run directory",
            )
        name = f"{generate_env}_random_{size}.hdf5"
        target = os.path.join(os.fspath(default_dir or "."), name)
        return target, not os.path.exists(target)
    path = os.fspath(path)
    exists = os.path.exists(path)
    if exists and generate:
        raise ConfigError(
            "dataset.generate",
            True,
            f"dataset.path={path} exists and generating would overwrite it",
            "drop dataset.generate=true to read it, or give a new dataset.path",
        )
    if not exists and not generate:
        raise DatasetError(
            path,
            None,
            "file not found",
            "check dataset.path; to collect uniform-random data there add dataset.generate=true "
            "dataset.generate_env=ENV",
        )
    if generate and generate_env is None:
        raise ConfigError(
            "dataset.generate_env",
            None,
            "dataset.generate=true needs an env to collect in",
            "set dataset.generate_env=HalfCheetah-v5 (a gymnasium id)",
        )
    return path, generate


def check_env_id(key: str, value, *, optional: bool = True) -> None:
    """``value`` is a gymnasium id (or an alias such as ``halfcheetah``) that can be made."""
    if value is None and optional:
        return
    if not isinstance(value, str) or not value:
        raise ConfigError(key, value, "must be a gymnasium id", f"{key}=HalfCheetah-v5")
    try:
        resolve_gym_id(value)
    except (KeyError, ValueError) as err:
        problem = err.problem if isinstance(err, ConfigError) else str(err).strip("'\"")
        fix = "pass a registered gymnasium id such as HalfCheetah-v5, Hopper-v5 or Walker2d-v5"
        raise UnknownNameError(key, value, problem, fix) from None


def check_dataset_config(dataset, prefix: str = "dataset") -> None:
    """The ``dataset`` group's sources: a path (an existing file, not a folder) and the env ids
    of the data and of its generation (the collection settings' ranges are checked by
    :class:`~torchrl_maple.configs.DatasetConfig`)."""
    path = dataset.get("path")
    if path is not None and os.path.isdir(str(path)):
        raise ConfigError(
            f"{prefix}.path", path, "is a folder", "pass a D4RL-format .hdf5 file inside it"
        )
    check_env_id(f"{prefix}.env_id", dataset.get("env_id"))
    check_env_id(f"{prefix}.generate_env", dataset.get("generate_env"))
