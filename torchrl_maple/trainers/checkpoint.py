"""Checkpoints of the offline trainers, in the one format (:mod:`torchrl_maple.checkpoint`).

A trainer checkpoint holds the networks (for MAPLE: actor, critics, targets, both context
extractors, ``log_alpha``, the loss module's ``state_dict``), the optimizer, the epoch, the metric
history, the time spent per phase, the RNG states (torch, numpy, python, the model env's
generator) and the config; its ``kind`` is the trainer's (``"maple"`` for MAPLE and MOPO, a
baseline's own).
"""

from __future__ import annotations

import os

from torchrl_maple.checkpoint import load_checkpoint, save_checkpoint


def save_trainer(trainer, path: str, extra: dict | None = None) -> str:
    """Write ``trainer.checkpoint_state()`` (+ ``extra``) to ``path`` atomically."""
    state = {**trainer.checkpoint_state(), **(extra or {})}
    return str(save_checkpoint(path, trainer.kind, state))


def load_trainer(trainer, path: str) -> dict:
    """Restore ``trainer`` from ``path`` (written by :func:`save_trainer`); returns the payload."""
    path = os.fspath(path)
    state = load_checkpoint(path, trainer.kind)
    trainer.restore(state, path)
    return state
