"""Validate first: every check a run needs, done before any collection, training or writing.

A MAPLE run at the paper's scale trains a world model for hours before its first policy update;
a wrong setting found after that wastes all of it. The recipes call these functions first:

* :func:`check_trainer_config`, :func:`check_algo_config`, :func:`check_world_model_config` --
  every entry of the ``trainer``, ``algo`` and ``world_model`` sections (types, ranges, known
  names), each error naming the entry (``trainer.batch_size=0``) and the fix;
* :func:`check_dataset_env` -- the dataset against the env it will be deployed in: observation,
  next-observation and action dims, the reward's shape, actions inside the action box (with a
  tolerance), and the env id of the dataset's metadata (a mismatch is an error unless
  ``allow_env_mismatch``);
* :func:`check_dataset_size` -- enough transitions for a holdout and a training split;
* :func:`check_world_model_file` -- a world model to load is readable, intact (checksum) and
  fits the dataset, before anything else runs.

All raise :class:`~torchrl_maple.errors.ConfigError`, :class:`~torchrl_maple.errors.DatasetError`
or :class:`~torchrl_maple.errors.CheckpointError`. Sections are plain mappings (the library never
sees hydra).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from torchrl_maple import keys as K
from torchrl_maple.errors import CheckpointError, ConfigError, DatasetError, UnknownNameError

MIN_TRANSITIONS = 5
"""Fewest transitions a world model trains on: a holdout of ``int(0.2 N) >= 1`` plus training."""


# --------------------------------------------------------------------------- scalar checks
def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def is_finite_number(value) -> bool:
    """A finite int or float (numpy's too), not a bool."""
    numeric = (int, float, np.integer, np.floating)
    return isinstance(value, numeric) and not isinstance(value, bool) and math.isfinite(value)


UPPER_BOUNDS = {
    "batch_size": 65_536,
    "rollout_batch_size": 4_000_000,
    "model_pool_size": 100_000_000,
    "eval_episodes": 1000,
    "episodes": 1000,
    "num_members": 1000,
    "threads": 1024,
    "n_jobs": 1024,
}
"""Largest value of a count the code can run, by the key's last part (``trainer.batch_size``):
a batch, the vectorised evaluation envs (one per episode) or an ensemble above it would exhaust
memory at start-up or at the first update (``batch_size=1e9`` asks for ~44 GB)."""


def upper_bound(key: str) -> int | None:
    """:data:`UPPER_BOUNDS` of ``key``'s last dotted part, ``None`` where there is none."""
    return UPPER_BOUNDS.get(str(key).rsplit(".", 1)[-1])


def positive_int(
    key: str, value, *, optional: bool = False, minimum: int = 1, maximum: int | None = None
) -> None:
    """``value`` is an int in ``[minimum, maximum]`` (``None`` allowed with ``optional``);
    ``maximum`` defaults to :func:`upper_bound` of ``key``."""
    if optional and value is None:
        return
    maximum = upper_bound(key) if maximum is None else maximum
    if not _is_int(value) or value < minimum or (maximum is not None and value > maximum):
        span = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ConfigError(key, value, f"must be an integer {span}", f"set {key}=<int {span}>")


def check_interval(name: str, bounds) -> tuple[float, float] | None:
    """``bounds`` is ``None`` or ``(low, high)`` with ``low < high`` (no NaN); returns floats."""
    if bounds is None:
        return None
    low, high = (float(b) for b in bounds)
    if not low < high:  # also NaN
        raise ValueError(f"{name} must be (low, high) with low < high, got {bounds}")
    return low, high


def number_in(
    key: str,
    value,
    low: float | None = None,
    high: float | None = None,
    *,
    open_low: bool = False,
    optional: bool = False,
) -> None:
    """``value`` is a finite number in ``[low, high]`` (``(low, high]`` with ``open_low``)."""
    if optional and value is None:
        return
    if not is_finite_number(value):
        raise ConfigError(key, value, "must be a finite number", f"set {key}=<number>")
    too_low = low is not None and (value <= low if open_low else value < low)
    if too_low or (high is not None and value > high):
        left = "(" if open_low else "["
        span = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}]"
        raise ConfigError(key, value, f"must be in {span}", f"set {key} inside {span}")


def one_of(key: str, value, choices, *, optional: bool = False) -> None:
    """``value`` is one of ``choices`` (an :class:`UnknownNameError` naming them otherwise)."""
    if optional and value is None:
        return
    if value not in choices:
        first = next((c for c in choices if c is not None), None)
        fix = None if first is None else f"set {key}={first}"
        raise UnknownNameError(key, value, f"unknown; choose one of {list(choices)}", fix)


def int_list(
    key: str,
    value,
    *,
    minimum: int = 0,
    maximum: int | None = None,
    unique: bool = True,
    example: str | None = None,
) -> list[int]:
    """A non-empty list of integers in ``[minimum, maximum]``, without repeats (``unique``)."""
    example = example or f"{key}=[{minimum},{minimum + 1}]"
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
        raise ConfigError(key, value, "must be a non-empty list of integers", example)
    for item in value:
        if not _is_int(item) or item < minimum or (maximum is not None and item > maximum):
            span = f"[{minimum}, {'inf' if maximum is None else maximum}]"
            raise ConfigError(key, list(value), f"{item!r} is not an integer in {span}", example)
    _no_repeats(key, value, unique)
    return [int(v) for v in value]


def name_list(key: str, value, choices: Sequence[str] | None = None, example: str = "") -> list:
    """A non-empty list of names (of ``choices`` when given), without repeats."""
    fix = example or (f"{key}=[{','.join(map(str, list(choices)[:2]))}]" if choices else None)
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
        raise ConfigError(key, value, "must be a non-empty list", fix)
    if choices is not None:
        bad = [v for v in value if v not in choices]
        if bad:
            raise UnknownNameError(
                key, list(value), f"unknown {bad}; choose from {list(choices)}", fix
            )
    _no_repeats(key, value, True)
    return list(value)


def _no_repeats(key: str, value, unique: bool) -> None:
    seen = [v for i, v in enumerate(value) if v in list(value)[:i]]
    if unique and seen:
        raise ConfigError(
            key, list(value), f"names {seen[0]!r} more than once", "list each entry once"
        )


def layer_widths(key: str, value, example: str | None = None) -> list[int]:
    """A network's hidden widths: a non-empty list of integers ``>= 1`` (repeats allowed)."""
    return int_list(key, value, minimum=1, unique=False, example=example or f"{key}=[256,256]")


# --------------------------------------------------------------------------- config sections
TRAINER_INTS = (
    "rollout_batch_size",
    "model_pool_size",
    "batch_size",
    "steps_per_epoch",
    "epochs",
    "refresh_every",
    "eval_every",
    "eval_episodes",
    "checkpoint_every",
)


def check_trainer_config(trainer: Mapping, prefix: str = "trainer") -> None:
    """The MAPLE/MOPO trainer section (``recipes/config/trainer``), every entry checked."""
    for name in TRAINER_INTS:
        if name in trainer:
            positive_int(f"{prefix}.{name}", trainer[name])
    positive_int(f"{prefix}.eval_max_steps", trainer.get("eval_max_steps"), optional=True)
    number_in(f"{prefix}.real_ratio", trainer.get("real_ratio", 0.05), 0.0, 1.0)
    number_in(f"{prefix}.lr", trainer.get("lr", 3e-4), 0.0, open_low=True)
    number_in(f"{prefix}.gamma", trainer.get("gamma", 0.99), 0.0, 1.0, open_low=True)
    number_in(f"{prefix}.tau", trainer.get("tau", 5e-3), 0.0, 1.0, open_low=True)
    number_in(f"{prefix}.alpha_init", trainer.get("alpha_init", 1.0), 0.0, open_low=True)
    number_in(f"{prefix}.target_entropy", trainer.get("target_entropy"), optional=True)


def check_algo_config(algo: Mapping, env_id: str | None = None, prefix: str = "algo") -> None:
    """The algorithm section (``recipes/config/algo``): sizes, penalty, member choice and the
    termination rule (``algo.termination``, else ``env_id``'s family) must all be known."""
    from torchrl_maple.envs import get_termination

    if algo.get("context", False):
        positive_int(f"{prefix}.hidden_size", algo.get("hidden_size"))
        positive_int(f"{prefix}.context_dim", algo.get("context_dim"))
    for name in ("actor_hidden", "critic_hidden"):
        if name in algo:
            layer_widths(f"{prefix}.{name}", algo[name])
    positive_int(f"{prefix}.horizon", algo.get("horizon"), optional=True)
    number_in(f"{prefix}.penalty_coef", algo.get("penalty_coef"), 0.0, optional=True)
    number_in(f"{prefix}.penalty_clip", algo.get("penalty_clip"), 0.0, optional=True)
    one_of(f"{prefix}.penalty_over", algo.get("penalty_over", "all"), ("all", "elites"))
    one_of(
        f"{prefix}.member_choice", algo.get("member_choice", "trajectory"), ("trajectory", "step")
    )
    rule = algo.get("termination") or env_id
    if rule is not None:
        try:
            get_termination(rule)
        except (KeyError, ValueError) as err:
            key = f"{prefix}.termination" if algo.get("termination") else "env_id"
            raise UnknownNameError(
                key,
                rule,
                str(err).strip("'\""),
                f"set {prefix}.termination to a known rule (e.g. none)",
            ) from None


def check_world_model_config(
    world_model: Mapping, n_transitions: int | None = None, prefix: str = "world_model"
) -> None:
    """The world-model section: sizes, training settings and, with ``n_transitions``, a dataset
    large enough for its holdout (:func:`check_dataset_size`)."""
    members = world_model.get("num_members", 20)
    positive_int(f"{prefix}.num_members", members)
    elites = world_model.get("num_elites")
    if elites is not None and (not _is_int(elites) or not 1 <= elites <= members):
        raise ConfigError(
            f"{prefix}.num_elites", elites, f"must be in [1, num_members={members}]", "or null"
        )
    for name in ("hidden", "layers", "patience", "batch_size"):
        if name in world_model:
            positive_int(f"{prefix}.{name}", world_model[name])
    positive_int(f"{prefix}.max_epochs", world_model.get("max_epochs"), optional=True)
    positive_int(f"{prefix}.holdout_size", world_model.get("holdout_size"), optional=True)
    number_in(f"{prefix}.lr", world_model.get("lr", 1e-3), 0.0, open_low=True)
    number_in(
        f"{prefix}.max_seconds", world_model.get("max_seconds"), 0.0, open_low=True, optional=True
    )
    number_in(
        f"{prefix}.checkpoint_seconds", world_model.get("checkpoint_seconds"), 0.0, optional=True
    )
    if n_transitions is not None and not world_model.get("path"):
        check_dataset_size(n_transitions, holdout_size=world_model.get("holdout_size"))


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


# --------------------------------------------------------------------------- dataset vs env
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

    from torchrl_maple.data import resolve_gym_id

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
    from torchrl_maple.data import resolve_gym_id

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


# --------------------------------------------------------------------------- files
def check_world_model_file(path, dataset=None) -> dict:
    """A world model to load: exists, readable, checksum intact, and (with ``dataset``) fits
    its dims. Returns the file's payload."""
    from torchrl_maple.world_model.file_format import read_world_model_file

    payload = read_world_model_file(path)
    cfg = payload["model_config"]
    if dataset is not None and (dataset.observation_dim, dataset.action_dim) != (
        cfg["obs_dim"],
        cfg["act_dim"],
    ):
        raise CheckpointError(
            path,
            f"world model has obs_dim={cfg['obs_dim']}, act_dim={cfg['act_dim']}, the dataset "
            f"obs_dim={dataset.observation_dim}, act_dim={dataset.action_dim}",
            "train a world model on this dataset (leave world_model.path null)",
        )
    return payload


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
    import os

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


# --------------------------------------------------------------------------- resume
RESUME_SAFE_KEYS = (
    "progress",
    "logger",
    "resume",
    "threads",
    "checkpoint_dir",
    "trainer.checkpoint_every",
    "world_model.checkpoint_seconds",
    "allow_env_mismatch",
)
"""Config entries (and sections) a resume may change: they cannot change the result."""


def flatten_config(cfg: Mapping, prefix: str = "") -> dict:
    """``{"trainer": {"lr": 1}} -> {"trainer.lr": 1}`` (lists stay values)."""
    flat = {}
    for key, value in cfg.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            flat.update(flatten_config(value, name + "."))
        else:
            flat[name] = value
    return flat


def config_diffs(saved: Mapping, new: Mapping, skip=lambda key: False) -> list[str]:
    """``"key: old -> new"`` for each key (of flat mappings) whose values differ, sorted, except
    the keys ``skip`` accepts; a key missing on one side reads ``<unset>``."""
    return [
        f"{key}: {saved.get(key, '<unset>')!r} -> {new.get(key, '<unset>')!r}"
        for key in sorted(set(saved) | set(new))
        if not skip(key) and saved.get(key) != new.get(key)
    ]


def check_resume_config(
    saved: Mapping | None,
    new: Mapping,
    *,
    checkpoint_epoch: int,
    epochs_key: str = "trainer.epochs",
    safe: tuple[str, ...] = RESUME_SAFE_KEYS,
    path: object = "checkpoint",
) -> None:
    """Refuse a resume whose config differs from the checkpoint's, except in ``safe`` entries
    and a number of epochs (``epochs_key``) of at least the checkpoint's epoch.

    Raises:
        ConfigError: naming every differing key with both values.
    """
    if saved is None:
        return
    old, cur = flatten_config(saved), flatten_config(new)

    def is_safe(key: str) -> bool:
        return key == epochs_key or any(key == s or key.startswith(s + ".") for s in safe)

    diffs = config_diffs(old, cur, skip=is_safe)
    epochs = cur.get(epochs_key)
    if epochs is not None and epochs < checkpoint_epoch:
        diffs.append(f"{epochs_key}: {epochs} is below the checkpoint's epoch {checkpoint_epoch}")
    if diffs:
        raise ConfigError(
            "resume",
            True,
            f"the config differs from the one {path} was written with, in " + "; ".join(diffs),
            "resume with the saved config (drop those overrides), or start a new run in "
            "another directory; only "
            + ", ".join((*safe, "a larger " + epochs_key))
            + " may change",
        )


def check_resume_dir(directory, config: Mapping, kind: str | None = None) -> int | None:
    """Before any work: if ``directory`` holds a trainer checkpoint (of ``kind``), its checksum
    is intact and ``config`` may resume it (:func:`check_resume_config`). Returns its epoch, or
    ``None`` when there is no checkpoint yet."""
    from torchrl_maple.checkpoint import load_checkpoint
    from torchrl_maple.trainers.checkpoint import latest_checkpoint

    path = latest_checkpoint(directory)
    if path is None:
        return None
    state = load_checkpoint(path, kind)
    epoch = int(state["epoch"])
    check_resume_config(state.get("run_config"), config, checkpoint_epoch=epoch, path=path)
    return epoch


def check_resume_has_checkpoint(resume, run_dir, candidates) -> None:
    """``resume=true`` needs something to resume: one of ``candidates`` (paths) must exist.

    Raises:
        ConfigError: naming the run directory, the files looked for and the fix.
    """
    import os

    if not resume or any(os.path.isfile(p) for p in candidates):
        return
    names = ", ".join(str(p) for p in candidates)
    raise ConfigError(
        "resume",
        True,
        f"nothing to resume in {run_dir}: none of {names} exists",
        "pass hydra.run.dir=<the killed run's directory>, or drop resume=true to start a new run",
    )


def check_maple_config(
    cfg: Mapping, *, env_id: str | None = None, n_transitions: int | None = None
) -> None:
    """A MAPLE/MOPO run's config: ``seed``, the ``trainer``, ``algo`` and ``world_model``
    sections (with ``env_id``: the termination rule; with ``n_transitions``: the dataset size)."""
    seed = cfg.get("seed", 0)
    if not _is_int(seed) or not 0 <= seed <= 2**32 - 1:
        raise ConfigError("seed", seed, f"must be an integer in [0, {2**32 - 1}]", "seed=0")
    check_trainer_config(cfg.get("trainer") or {})
    check_algo_config(cfg.get("algo") or {}, env_id)
    check_world_model_config(cfg.get("world_model") or {}, n_transitions)
