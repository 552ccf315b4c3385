"""Safe files: atomic writes, checksummed torch files and strict JSON.

* Atomic: a temporary file in the same folder, then ``os.replace``; a crash mid-write never
  leaves a half-written checkpoint, model or summary behind (readers see the old file or the new
  one), and :func:`remove_stale_tmp` clears the temporary files a killed writer left.
* Checksummed: :func:`atomic_torch_save` seals the serialised object with its SHA-256;
  :func:`load_torch_file` checks it and turns any unreadable file (missing, empty, truncated,
  text, bit-flipped) into one :class:`~torchrl_maple.errors.CheckpointError` naming the file.
  Files written before sealing existed (no checksum) still load.
* Strict JSON: :func:`atomic_write_json` writes ``null`` for NaN, inf and missing numbers, so
  every JSON file the package writes parses with strict parsers.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from torchrl_maple.errors import CheckpointError, CheckpointNotFoundError

SEALED_FORMAT = "torchrl_maple.sealed/1"
"""Format tag of a checksummed torch file: ``{"format", "sha256", "payload": bytes}``."""
_TMP = re.compile(r"^\.(?P<name>.+)\.tmp(?P<pid>\d+)$")
log = logging.getLogger(__name__)


def _replace_via_tmp(path: str | os.PathLike, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return pid != 0


def remove_stale_tmp(directory: str | os.PathLike) -> list[Path]:
    """Delete the temporary files (``.NAME.tmpPID``) that writers killed mid-write left in
    ``directory``; files of a still-running writer are kept. Returns the removed paths."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    removed = []
    for entry in directory.iterdir():
        match = _TMP.match(entry.name)
        if match and entry.is_file() and not _pid_alive(int(match["pid"])):
            entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def atomic_torch_save(obj, path: str | os.PathLike, *, checksum: bool = True) -> Path:
    """``torch.save(obj, path)``, atomically; with ``checksum`` the file carries the SHA-256 of
    the serialised object, checked by :func:`load_torch_file`."""
    if not checksum:
        return _replace_via_tmp(path, lambda tmp: torch.save(obj, tmp))
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    payload = buffer.getvalue()
    sealed = {
        "format": SEALED_FORMAT,
        "sha256": hashlib.sha256(payload).hexdigest(),
        "nbytes": len(payload),
        "payload": payload,
    }
    return _replace_via_tmp(path, lambda tmp: torch.save(sealed, tmp))


def load_torch_file(
    path: str | os.PathLike,
    *,
    what: str = "checkpoint",
    fix: str | None = None,
    weights_only: bool = False,
):
    """Read a file written by :func:`atomic_torch_save` (or a plain ``torch.save``).

    Raises:
        CheckpointNotFoundError: no such file.
        CheckpointError: the file is empty, cannot be read (truncated, text, not a torch file)
            or fails its checksum; the message names the file, ``what`` it should be and ``fix``.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointNotFoundError(path, f"{what} file not found", fix)
    if path.stat().st_size == 0:
        raise CheckpointError(path, f"empty file (0 bytes), not a {what}", fix)
    outer = _torch_load(path, path, what, fix, weights_only)
    if not (isinstance(outer, dict) and outer.get("format") == SEALED_FORMAT):
        return outer  # written before checksums existed
    payload = outer.get("payload")
    if not isinstance(payload, bytes) or hashlib.sha256(payload).hexdigest() != outer.get("sha256"):
        raise CheckpointError(
            path,
            f"checksum mismatch: the {what} is corrupted (changed or damaged since it was written)",
            fix or "restore the file from a good copy, or write it again",
        )
    return _torch_load(io.BytesIO(payload), path, what, fix, weights_only)


def _torch_load(source, path: Path, what: str, fix: str | None, weights_only: bool):
    try:
        return torch.load(source, map_location="cpu", weights_only=weights_only)
    except Exception as err:  # noqa: BLE001 - any failure to unpickle means an unusable file
        reason = f"{type(err).__name__}: {err}".splitlines()[0][:200]
        raise CheckpointError(
            path,
            f"cannot read the file as a {what} (truncated, damaged or not a torch file; {reason})",
            fix or "pass a file written by this package",
        ) from None


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()


def to_strict_json(obj):
    """``obj`` with only strict-JSON values: non-finite floats become ``None``, tensors and
    NumPy values become lists and numbers, tuples lists, keys strings, anything else ``str``."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, Mapping):  # dict, OmegaConf's DictConfig
        return {str(k): to_strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (Sequence, set)) and not isinstance(obj, bytes):  # list, tuple, ListConfig
        return [to_strict_json(v) for v in obj]
    if isinstance(obj, (torch.Tensor, np.ndarray, np.generic)):
        return to_strict_json(obj.tolist())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return str(obj)


def atomic_write_json(obj, path: str | os.PathLike, *, indent: int = 1) -> Path:
    """Write ``obj`` as strict JSON to ``path``, atomically (NaN/inf become ``null``)."""
    text = json.dumps(to_strict_json(obj), indent=indent, allow_nan=False) + "\n"
    return _replace_via_tmp(path, lambda tmp: Path(tmp).write_text(text))
