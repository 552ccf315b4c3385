"""Atomic file writes: a temporary file in the same folder, then ``os.replace``.

A crash mid-write never leaves a half-written checkpoint, model or summary behind: readers and
resumed runs see either the old file or the new one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch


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


def atomic_torch_save(obj, path: str | os.PathLike) -> Path:
    """``torch.save(obj, path)``, atomically."""
    return _replace_via_tmp(path, lambda tmp: torch.save(obj, tmp))


def atomic_write_json(obj, path: str | os.PathLike, *, indent: int = 1) -> Path:
    """Write ``obj`` as JSON to ``path``, atomically (non-JSON values become strings)."""
    text = json.dumps(obj, indent=indent, default=str) + "\n"
    return _replace_via_tmp(path, lambda tmp: Path(tmp).write_text(text))
