"""Hooks of :class:`~torchrl_maple.trainers.MapleTrainer`: the parts of Algorithm 1 a user swaps.

A hook is any object with some of ``on_train_start(trainer)``, ``pre_epoch(trainer)``,
``post_rollout(trainer, rollout) -> rollout``, ``post_epoch(trainer, metrics)`` and
``on_train_end(trainer)``; hooks run in the order of ``priority`` (lower first). The penalty, the
termination rule and the state bounds belong to the model env's constructor
(:func:`~torchrl_maple.envs.make_model_env`): no hook changes them.

* :class:`HiddenStateRefresh` -- re-infer the offline recurrent states every 4 epochs (B.2.3);
* :class:`Evaluation` -- deployment in the real env (``evaluate_policy``);
* :class:`LogMetrics` -- every epoch metric to a TorchRL logger (CSV, TensorBoard, W&B);
* :class:`Checkpointing` -- atomic checkpoints every K epochs, and resume.
"""

from __future__ import annotations

import os
import time

from torchrl_maple.evaluation import evaluate_policy
from torchrl_maple.trainers.checkpoint import (
    LATEST,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)


class HiddenStateRefresh:
    """Re-infer the offline data's recurrent states every ``every`` epochs (paper: 4)."""

    priority = 5

    def __init__(self, every: int = 4):
        if every < 1:
            raise ValueError(f"refresh every must be >= 1 epoch, got {every}")
        self.every = every
        self._fresh = False

    def pre_epoch(self, trainer) -> None:
        if trainer.recurrent and (not self._fresh or trainer.epoch % self.every == 0):
            trainer.refresh_hidden_states()
            self._fresh = True


class Evaluation:
    """Deploy the policy in the real env every ``every`` epochs (and after the last).

    Writes ``eval/return``, ``eval/return_std`` and ``eval/normalized_score`` into the epoch's
    metrics.
    """

    priority = 20

    def __init__(
        self,
        env_id: str,
        *,
        episodes: int = 10,
        every: int = 1,
        seed: int = 10_000,
        max_steps: int | None = None,
    ):
        if every < 1 or episodes < 1:
            raise ValueError(
                f"evaluation needs every >= 1 and episodes >= 1, got {every}, {episodes}"
            )
        self.env_id, self.episodes, self.every = env_id, episodes, every
        self.seed, self.max_steps = seed, max_steps

    def evaluate(self, trainer) -> dict:
        return evaluate_policy(
            trainer.policy,
            self.env_id,
            episodes=self.episodes,
            seed=self.seed,
            hidden_shapes=trainer.policy_hidden_shapes,
            max_steps=self.max_steps,
        )

    def post_epoch(self, trainer, metrics: dict) -> None:
        if trainer.epoch % self.every and trainer.epoch != trainer.config.epochs:
            return
        t0 = time.perf_counter()
        out = self.evaluate(trainer)
        metrics["eval/return"] = out["return"]
        metrics["eval/return_std"] = out["return_std"]
        metrics["eval/normalized_score"] = out["normalized_score"]
        trainer.phase_seconds["evaluation"] += time.perf_counter() - t0


class LogMetrics:
    """Log each epoch's numeric metrics to a TorchRL logger (``log_scalar(name, value, step)``)."""

    priority = 80

    def __init__(self, logger):
        self.logger = logger

    def post_epoch(self, trainer, metrics: dict) -> None:
        for name, value in metrics.items():
            if name != "epoch" and isinstance(value, (int, float)):
                self.logger.log_scalar(name, float(value), step=trainer.epoch)
        for name, value in trainer.phase_seconds.items():
            self.logger.log_scalar(f"time/{name}", value, step=trainer.epoch)


class Checkpointing:
    """Atomic checkpoints every ``every`` epochs (and after the last); ``resume`` continues.

    Args:
        directory: where ``checkpoint.pt`` (the latest) is written.
        every: epochs between checkpoints.
        keep_all: also keep ``checkpoint_{epoch:04d}.pt`` of every checkpointed epoch.
        resume: on train start, restore ``directory/checkpoint.pt`` if it exists.
        config: anything JSON-like (e.g. the hydra config) stored alongside.
    """

    priority = 90

    def __init__(
        self,
        directory: str,
        *,
        every: int = 10,
        keep_all: bool = False,
        resume: bool = False,
        config: dict | None = None,
    ):
        if every < 1:
            raise ValueError(f"checkpoint every must be >= 1 epoch, got {every}")
        self.directory, self.every, self.keep_all = os.fspath(directory), every, keep_all
        self.resume, self.config = resume, config
        self.resumed_from: str | None = None

    def on_train_start(self, trainer) -> None:
        path = latest_checkpoint(self.directory) if self.resume else None
        if path is not None:
            load_checkpoint(trainer, path)
            self.resumed_from = path

    def post_epoch(self, trainer, metrics: dict) -> None:
        if trainer.epoch % self.every and trainer.epoch != trainer.config.epochs:
            return
        trainer.history.append(metrics)  # the epoch's metrics belong to its checkpoint
        try:
            extra = {"run_config": self.config}
            save_checkpoint(trainer, os.path.join(self.directory, LATEST), extra)
            if self.keep_all:
                name = f"checkpoint_{trainer.epoch:04d}.pt"
                save_checkpoint(trainer, os.path.join(self.directory, name), extra)
        finally:
            trainer.history.pop()
