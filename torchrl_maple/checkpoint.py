"""The one checkpoint format of every trainer: MAPLE/MOPO, the world model, behaviour SAC.

A checkpoint is one ``torch.save`` file holding a dict::

    {"format": "torchrl_maple.checkpoint/1", "kind": "maple" | "world_model" | "behavior_sac" | ...,
     "versions": {package: version}, **state}

where ``state`` is what the trainer needs to resume or rebuild (its networks' ``state_dict``s,
optimizers, counters, RNG states, config). It is written atomically (a temporary file in the
same folder, then ``os.replace``, :mod:`torchrl_maple.io`): a run killed while writing keeps its
previous checkpoint. :func:`save_checkpoint` and :func:`load_checkpoint` are the only writer and
reader, so that checks (checksums, config comparison on resume) can wrap them in one place.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from torchrl_maple.io import atomic_torch_save

FORMAT = "torchrl_maple.checkpoint/1"
LEGACY_FORMATS = {
    "torchrl_maple.maple_checkpoint/1": "maple",
    "torchrl_maple.world_model/1": "world_model",
}
"""Formats written before the unified one, still read (their payload has the same keys)."""
LEGACY_BEHAVIOR_KEYS = {"env_id", "step", "loss", "optimizers", "buffer", "rng"}
"""A behaviour-SAC checkpoint written before the unified format had no ``format`` key."""


class CheckpointError(ValueError):
    """A file that is not a checkpoint of the expected kind (names the file and the fix)."""


def save_checkpoint(path: str | os.PathLike, kind: str, state: dict) -> Path:
    """Write ``state`` as a ``kind`` checkpoint to ``path``, atomically; returns the path."""
    from torchrl_maple.data.gym_utils import package_versions

    reserved = {"format", "kind", "versions"} & set(state)
    if reserved:
        raise ValueError(f"checkpoint state must not use the reserved keys {sorted(reserved)}")
    payload = {"format": FORMAT, "kind": str(kind), "versions": package_versions(), **state}
    return atomic_torch_save(payload, path)


def load_checkpoint(path: str | os.PathLike, kind: str | tuple[str, ...] | None = None) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` (or a legacy one); returns the
    payload. ``kind``: the kind(s) expected, else :class:`CheckpointError`."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(
            f"checkpoint {path!r} not found; pass a file written by a torchrl_maple trainer, "
            "or start without resume"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 -- any unreadable file gets the same clear error
        raise CheckpointError(f"cannot read {path!r} as a torch checkpoint: {err}") from None
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt is None and isinstance(payload, dict) and set(payload) >= LEGACY_BEHAVIOR_KEYS:
        payload = {**payload, "format": FORMAT, "kind": "behavior_sac"}
    elif fmt in LEGACY_FORMATS:
        payload = {**payload, "format": FORMAT, "kind": LEGACY_FORMATS[fmt]}
    elif fmt != FORMAT:
        raise CheckpointError(
            f"{path!r} is not a torchrl_maple checkpoint (format {fmt!r}, expected {FORMAT!r})"
        )
    kinds = (kind,) if isinstance(kind, str) else kind
    if kinds is not None and payload.get("kind") not in kinds:
        raise CheckpointError(
            f"{path!r} is a {payload.get('kind')!r} checkpoint, not {' or '.join(kinds)}; "
            "pass the file this trainer wrote"
        )
    return payload
