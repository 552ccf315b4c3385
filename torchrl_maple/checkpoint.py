"""The one checkpoint format of every trainer: MAPLE/MOPO, the world model, behaviour SAC.

A checkpoint is one sealed file (:func:`torchrl_maple.io.atomic_torch_save`: a magic line, a
JSON header with the SHA-256 of the payload, the raw ``torch.save`` payload) holding a dict::

    {"format": "torchrl_maple.checkpoint/1", "kind": "maple" | "world_model" | "behavior_sac" | ...,
     "versions": {package: version}, **state}

where ``state`` is what the trainer needs to resume or rebuild (its networks' ``state_dict``s,
optimizers, counters, RNG states, config). It is written atomically (a temporary file in the
same folder, then ``os.replace``, :mod:`torchrl_maple.io`): a run killed while writing keeps its
previous checkpoint. :func:`save_checkpoint` and :func:`load_checkpoint` are the only writer and
reader: the checksum is checked on the raw bytes before anything is deserialised, the payload
is read with ``torch.load(weights_only=True)`` (no code in a file runs), and a file that is
missing, empty, truncated, text, bit-flipped, holds arbitrary objects or is of another kind
raises one :class:`~torchrl_maple.errors.CheckpointError` naming it. The state must therefore
be plain data: tensors, containers, numbers, strings, plain NumPy arrays.

A trainer's latest checkpoint is ``LATEST`` in its checkpoint directory
(:func:`latest_checkpoint`). Resuming is strict: :func:`check_resume_config` refuses a config
that differs from the one the checkpoint was written with, except in ``RESUME_SAFE_KEYS``;
:func:`check_resume_dir` checks a directory's checkpoint before any work and
:func:`check_run_folder` refuses ``resume=true`` with nothing to resume, and a new run into
a folder whose training state it would overwrite.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from torchrl_maple.errors import CheckpointError, ConfigError, ResultsError
from torchrl_maple.io import atomic_torch_save, load_torch_file, plain_data
from torchrl_maple.summaries import read_json_object, recipe_finished

FORMAT = "torchrl_maple.checkpoint/1"
LEGACY_FORMATS = {
    "torchrl_maple.maple_checkpoint/1": "maple",
    "torchrl_maple.world_model/1": "world_model",
}
"""Formats written before the unified one, still read (their payload has the same keys)."""
LEGACY_BEHAVIOR_KEYS = {"env_id", "step", "loss", "optimizers", "buffer", "rng"}
"""A behaviour-SAC checkpoint written before the unified format had no ``format`` key."""


__all__ = [
    "FORMAT",
    "LATEST",
    "RESUME_SAFE_KEYS",
    "CheckpointError",
    "check_resume_config",
    "check_resume_dir",
    "check_run_folder",
    "config_diffs",
    "flatten_config",
    "latest_checkpoint",
    "load_checkpoint",
    "save_checkpoint",
]
_FIX = "pass a file written by a torchrl_maple trainer, or start without resume"


def save_checkpoint(path: str | os.PathLike, kind: str, state: dict) -> Path:
    """Write ``state`` as a ``kind`` checkpoint to ``path``, atomically; returns the path."""
    from torchrl_maple.data.gym_utils import package_versions

    reserved = {"format", "kind", "versions"} & set(state)
    if reserved:
        raise ValueError(f"checkpoint state must not use the reserved keys {sorted(reserved)}")
    payload = {"format": FORMAT, "kind": str(kind), "versions": package_versions(), **state}
    # plain data only (configs become dicts), so that the file loads with weights_only=True
    return atomic_torch_save(plain_data(payload, f"{kind} checkpoint state"), path)


def load_checkpoint(path: str | os.PathLike, kind: str | tuple[str, ...] | None = None) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` (or a legacy one); returns the
    payload. ``kind``: the kind(s) expected, else :class:`CheckpointError`."""
    path = os.fspath(path)
    what = f"{' or '.join(kind) if isinstance(kind, tuple) else kind or 'torchrl_maple'} checkpoint"
    payload = load_torch_file(path, what=what, fix=_FIX)
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt is None and isinstance(payload, dict) and set(payload) >= LEGACY_BEHAVIOR_KEYS:
        payload = {**payload, "format": FORMAT, "kind": "behavior_sac"}
    elif fmt in LEGACY_FORMATS:
        payload = {**payload, "format": FORMAT, "kind": LEGACY_FORMATS[fmt]}
    elif fmt != FORMAT:
        raise CheckpointError(
            path, f"not a torchrl_maple checkpoint (format {fmt!r}, expected {FORMAT!r})", _FIX
        )
    kinds = (kind,) if isinstance(kind, str) else kind
    if kinds is not None and payload.get("kind") not in kinds:
        raise CheckpointError(
            path,
            f"a {payload.get('kind')!r} checkpoint, not {' or '.join(kinds)}",
            "pass the file this trainer wrote",
        )
    return payload


LATEST = "checkpoint.pt"
"""The file name of a trainer's latest checkpoint in its checkpoint directory."""


def latest_checkpoint(directory: str) -> str | None:
    """The latest checkpoint file in ``directory``, or ``None``."""
    path = os.path.join(os.fspath(directory), LATEST)
    return path if os.path.isfile(path) else None


# --------------------------------------------------------------------------- resume checks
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
    path = latest_checkpoint(directory)
    if path is None:
        return None
    state = load_checkpoint(path, kind)
    epoch = int(state["epoch"])
    check_resume_config(state.get("run_config"), config, checkpoint_epoch=epoch, path=path)
    return epoch


def check_run_folder(resume, run_dir, candidates) -> None:
    """A run and the folder it writes to agree, checked before any data is read.

    ``candidates`` are the training states this run would write (its checkpoint, a world
    model's training state, a trained world model). With ``resume=true`` one of them must
    exist; without it none may: starting over would overwrite an earlier run's state.

    Raises:
        ConfigError: naming the file (or the files looked for), whether the earlier run
            finished (its ``summary.json``), and the fix.
    """
    found = [Path(p) for p in candidates if os.path.isfile(p)]
    if resume and not found:
        names = ", ".join(str(p) for p in candidates)
        raise ConfigError(
            "resume",
            True,
            f"nothing to resume in {run_dir}: none of {names} exists",
            "pass hydra.run.dir=<the killed run's directory>, "
            "or drop resume=true to start a new run",
        )
    if resume or not found:
        return
    inside = Path(run_dir).resolve() in found[0].resolve().parents
    key = "hydra.run.dir" if inside else "checkpoint_dir"
    state = "finished" if _finished(run_dir) else "unfinished"
    raise ConfigError(
        key,
        str(run_dir if inside else found[0].parent),
        f"holds {found[0]} of an earlier, {state} run; starting over would overwrite it",
        f"pass resume=true to continue that run, or give a new {key} "
        "(or delete the folder) to start another",
    )


def _finished(run_dir) -> bool:
    """Whether ``run_dir``'s ``summary.json`` says its run finished (unreadable: no)."""
    path = Path(run_dir) / "summary.json"
    try:
        return path.is_file() and recipe_finished(read_json_object(path))
    except ResultsError:
        return False
