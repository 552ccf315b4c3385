"""Checkpoints of the world model's training, so that a killed run resumes where it stopped.

Training the ensemble (App. B.2.1) is the one long phase before policy learning: ~30 min for
MAPLE's m = 20 on two CPU cores, ~2 h for MAPLE-200's m = 200. A checkpoint holds what the next
epoch needs to continue exactly as an uninterrupted run would: the current weights, Adam's
state, every member's best weights and holdout MSE, the members' bootstrap samples (reshuffled
in place each epoch), the split generator's state, the epoch, the epochs without improvement,
the holdout history and the training seconds spent so far (``max_seconds`` caps the total over
all the processes of a run, not each one).

It is a ``world_model_training`` checkpoint of the one format (:mod:`torchrl_maple.checkpoint`:
atomic, checksummed), checked against the run's settings and dataset before it is used: a
resume with other sizes, another seed, learning rate, batch, holdout, precision or dataset is
refused with one error naming what differs.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import torch

from torchrl_maple.checkpoint import config_diffs, load_checkpoint, save_checkpoint
from torchrl_maple.errors import ConfigError

KIND = "world_model_training"
"""The checkpoint kind of a world model's training state (:mod:`torchrl_maple.checkpoint`)."""
FILENAME = "world_model_training.pt"
"""Its file name in a run's ``checkpoints/`` folder."""

__all__ = [
    "FILENAME",
    "KIND",
    "TrainingCheckpoint",
    "restore_training",
    "save_training",
    "training_checkpoint_path",
]


def training_checkpoint_path(run_dir) -> Path:
    """``<run_dir>/checkpoints/world_model_training.pt``: where the recipes keep the state."""
    return Path(run_dir) / "checkpoints" / FILENAME


class TrainingCheckpoint:
    """Where (``path``; ``None``: nowhere) and how often (``every`` seconds; ``0``: each epoch;
    ``None``: only when training stops) the training state is written; ``settings`` are what
    a resume must match (set by the trainer)."""

    def __init__(self, path=None, every: float | None = 300.0, settings: dict | None = None):
        self.path, self.every, self.settings = path, every, dict(settings or {})
        self._saved_at = time.perf_counter()

    def restore(self, resume: bool, **parts) -> dict:
        """The run's progress (``epoch``, ``stale``, ``history``, ``seconds``): from the file
        when ``resume`` and it exists (``parts`` restored in place), else a fresh start."""
        if resume and self.path is not None and os.path.isfile(self.path):
            return restore_training(self.path, self.settings, **parts)
        return {"epoch": 0, "stale": 0, "history": [], "seconds": 0.0}

    def save(self, run: dict, parts: dict, final: bool = False) -> None:
        """Write ``run`` and ``parts`` when ``final`` or ``every`` seconds after the last write."""
        if self.path is None:
            return
        due = self.every is not None and time.perf_counter() - self._saved_at >= self.every
        if final or due:
            save_training(self.path, self.settings, **run, **parts)
            self._saved_at = time.perf_counter()


def save_training(
    path,
    settings: dict,
    *,
    epoch: int,
    stale: int,
    history: list[torch.Tensor],
    seconds: float,
    model,
    optim,
    best,
    boot: torch.Tensor,
    gen: torch.Generator,
) -> None:
    """Write the training state after ``epoch`` to ``path`` (atomically)."""
    os.makedirs(os.path.dirname(os.path.abspath(os.fspath(path))), exist_ok=True)
    members = model.num_members
    state = {
        "settings": dict(settings),
        "epoch": int(epoch),
        "stale": int(stale),
        "history": torch.stack(history).cpu() if history else torch.zeros(0, members),
        "seconds": float(seconds),
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optim": optim.state_dict(),
        "best_mse": best.best.detach().cpu(),
        "best_state": {k: v.cpu() for k, v in best.state.items()},
        # indices < n_train; int32 halves the file (m = 200: 160 MB instead of 320 MB)
        "boot": boot.to("cpu", torch.int32),
        "generator": gen.get_state(),
    }
    save_checkpoint(path, KIND, state)


def restore_training(path, settings: dict, *, model, optim, best, boot, gen) -> dict:
    """Load ``path`` into the freshly built ``model``, ``optim``, ``best``, ``boot`` and ``gen``
    (in place) after checking it was written with the same ``settings``; returns ``epoch``,
    ``stale``, ``history`` (a list of ``[E]`` tensors) and ``seconds``.

    Raises:
        ConfigError: the checkpoint's settings (sizes, seed, dataset, ...) differ from these.
        CheckpointError: the file is not an intact ``world_model_training`` checkpoint.
    """
    state = load_checkpoint(path, KIND)
    _check_settings(path, state.get("settings") or {}, settings)
    device = boot.device
    model.load_state_dict(state["model"])
    optim.load_state_dict(state["optim"])
    best.best = state["best_mse"].to(device)
    for name, value in state["best_state"].items():
        best.state[name].copy_(value)
    boot.copy_(state["boot"].to(device, boot.dtype))
    gen.set_state(state["generator"])
    history = [row.to(device) for row in state["history"].unbind(0)]
    return {
        "epoch": int(state["epoch"]),
        "stale": int(state["stale"]),
        "history": history,
        "seconds": float(state["seconds"]),
    }


def _check_settings(path, saved: dict, current: dict) -> None:
    diffs = config_diffs(saved, current)
    if diffs:
        raise ConfigError(
            "resume",
            True,
            f"the world-model training checkpoint {os.fspath(path)} was written with other "
            "settings, in " + "; ".join(diffs),
            "resume with the same world_model settings, seed and dataset, or delete that file "
            "to train from the start",
        )
