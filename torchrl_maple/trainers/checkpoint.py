"""Atomic checkpoints of a :class:`~torchrl_maple.trainers.MapleTrainer`.

A checkpoint holds the networks (actor, critics, targets, both context extractors, ``log_alpha``:
the loss module's ``state_dict``), the optimizers, the epoch, the metric history, the time spent
per phase, the RNG states (torch, numpy, python, the model env's generator) and the config. It is
written to a temporary file in the same folder, then renamed over the old one (``os.replace`` is
atomic), so a run killed while writing keeps its previous checkpoint.
"""

from __future__ import annotations

import os
import random
from dataclasses import asdict

import numpy as np
import torch

from torchrl_maple.io import atomic_torch_save

FORMAT = "torchrl_maple.maple_checkpoint/1"
LATEST = "checkpoint.pt"


def atomic_save(obj, path: str) -> str:
    """``torch.save`` to ``path`` through a temporary file and a rename."""
    return str(atomic_torch_save(obj, path))


def trainer_state(trainer, extra: dict | None = None) -> dict:
    env = trainer.model_env
    gen = getattr(env, "generator", None) if env is not None else None
    return {
        "format": FORMAT,
        "epoch": trainer.epoch,
        "loss": trainer.loss.state_dict(),
        "optimizers": {k: opt.state_dict() for k, opt in trainer.optimizers.items()},
        "history": list(trainer.history),
        "phase_seconds": dict(trainer.phase_seconds),
        "config": asdict(trainer.config),
        "rng": {
            "torch": torch.get_rng_state(),
            "numpy": np.random.get_state(),
            "python": random.getstate(),
            "env": gen.get_state() if gen is not None else None,
        },
        **(extra or {}),
    }


def save_checkpoint(trainer, path: str, extra: dict | None = None) -> str:
    """Write the trainer's state to ``path`` atomically; returns the path."""
    return atomic_save(trainer_state(trainer, extra), path)


def load_checkpoint(trainer, path: str) -> dict:
    """Restore a trainer from ``path`` (written by :func:`save_checkpoint`); returns the payload."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(
            f"checkpoint {path!r} not found; pass a file written by "
            "CheckpointHook / save_checkpoint, or start without resume"
        )
    state = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(f"{path!r} is not a MAPLE trainer checkpoint (format {FORMAT!r})")
    try:
        trainer.loss.load_state_dict(state["loss"])
    except RuntimeError as err:
        raise ValueError(
            f"checkpoint {path!r} does not fit these networks (other dims or algo?): {err}"
        ) from None
    for name, opt in trainer.optimizers.items():
        opt.load_state_dict(state["optimizers"][name])
    trainer.epoch = int(state["epoch"])
    trainer.history = list(state["history"])
    trainer.phase_seconds.update(state["phase_seconds"])
    rng = state["rng"]
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])
    gen = getattr(trainer.model_env, "generator", None) if trainer.model_env is not None else None
    if gen is not None and rng.get("env") is not None:
        gen.set_state(rng["env"])
    return state


def latest_checkpoint(directory: str) -> str | None:
    """The latest checkpoint file in ``directory``, or ``None``."""
    path = os.path.join(os.fspath(directory), LATEST)
    return path if os.path.isfile(path) else None
