"""Mixed precision for MAPLE's three hot phases (ensemble training, model rollouts, SAC updates).

``precision="bf16"`` runs the matrix products of the networks in bfloat16 (CPUs with AMX-BF16
and GPUs with tensor cores run them several times faster than float32) while the master
weights, the optimizer state, the log-variance bounds, the std behind the penalty, the losses'
reductions and the targets stay float32; ``"fp32"`` is plain float32 everywhere. Which op runs
in which precision is listed in ``docs/speed.md``.

Examples:
    >>> import torch
    >>> with autocast("bf16", "cpu"):
    ...     (torch.ones(2, 2) @ torch.ones(2, 2)).dtype
    torch.bfloat16
    >>> check_precision("fp16")
    Traceback (most recent call last):
    ...
    ValueError: precision must be one of ('fp32', 'bf16'), got 'fp16'; use 'bf16' (fast) or 'fp32'
"""

from __future__ import annotations

import contextlib

import torch

PRECISIONS = ("fp32", "bf16")
DEFAULT_PRECISION = "bf16"
"""The default of the library and the recipes: the fastest setting that learns as fp32 does
(the evidence is in the README's Speed section)."""

_DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}


def check_precision(precision: str) -> str:
    """``precision`` if it is one of :data:`PRECISIONS`, else a ``ValueError`` naming the fix."""
    if precision not in PRECISIONS:
        raise ValueError(
            f"precision must be one of {PRECISIONS}, got {precision!r}; use 'bf16' (fast) or 'fp32'"
        )
    return precision


def compute_dtype(precision: str) -> torch.dtype:
    """The dtype of the matrix products: ``torch.bfloat16`` or ``torch.float32``."""
    return _DTYPES[check_precision(precision)]


def device_type(device) -> str:
    """``"cuda"``, ``"cpu"``, ... of a device, a device string or ``None`` (cpu)."""
    return torch.device("cpu" if device is None else device).type


def autocast(precision: str, device="cpu"):
    """``torch.autocast`` to bfloat16 on ``device``'s type for ``"bf16"``; no-op for ``"fp32"``."""
    if check_precision(precision) == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type(device), dtype=torch.bfloat16)
