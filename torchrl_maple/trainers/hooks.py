"""Hooks of the offline trainers (:class:`~torchrl_maple.trainers.OfflineTrainer`): TorchRL
``TrainerHookBase`` objects that register themselves on named stages.

* :class:`HiddenStateRefresh` -- re-infer the offline recurrent states every 4 epochs (B.2.3);
  ``setup`` and ``post_steps``;
* :class:`Evaluation` -- deployment in a real env built by an env *factory* (``post_steps``);
* :class:`LogMetrics` -- every epoch metric to a TorchRL logger (``epoch_end``);
* :class:`Checkpointing` -- atomic checkpoints every K epochs (``checkpoint``), resume (``setup``).

The penalty, the termination rule and the state bounds belong to the model env's constructor
(:func:`~torchrl_maple.envs.make_model_env`): no hook changes them. A custom per-epoch op is any
callable ``op(batch) -> dict | None`` registered with ``trainer.register_op("post_steps_log",
op)``: it runs after the evaluation and before logging and checkpoints.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable

from torchrl.trainers.trainers import TrainerHookBase

from torchrl_maple.checkpoint import LATEST, check_resume_config, latest_checkpoint, load_checkpoint
from torchrl_maple.evaluation import evaluate, make_eval_env
from torchrl_maple.io import drop_csv_rows_after, remove_stale_tmp
from torchrl_maple.trainers.checkpoint import load_trainer, save_trainer

log = logging.getLogger(__name__)


def _check_every(name: str, every: int) -> None:
    if not isinstance(every, int) or every < 1:
        raise ValueError(f"{name} every must be an int >= 1 epoch, got {every!r}")


class HiddenStateRefresh(TrainerHookBase):
    """Re-infer the offline data's recurrent states at start and every ``every`` epochs
    (paper: 4), before the next rollout round."""

    def __init__(self, every: int = 4):
        _check_every("refresh", every)
        self.every = every

    def register(self, trainer, name: str = "hidden_state_refresh") -> None:
        self.trainer = trainer
        trainer.register_op("setup", self.refresh)
        trainer.register_op("post_steps", self)
        trainer.register_module(name, self)

    def refresh(self) -> None:
        if getattr(self.trainer, "recurrent", False):
            self.trainer.refresh_hidden_states()

    def __call__(self) -> None:
        trainer = self.trainer
        if trainer.epoch % self.every == 0 and trainer.epoch < trainer.epochs:
            self.refresh()

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        return None


class Evaluation(TrainerHookBase):
    """Deploy the trainer's policy every ``every`` epochs (and after the last) in the env that
    ``env_factory()`` builds (a TorchRL env, a gymnasium env, or a batched one: e.g.
    ``gym_env_factory("Hopper-v5", num_envs=10)`` or a perturbed MuJoCo env's factory).

    Writes ``eval/return``, ``eval/return_std`` and ``eval/normalized_score`` (``None`` for an
    env without D4RL reference returns) into the epoch's metrics. The env is wrapped once with
    what the policy reads (``make_eval_env``: recurrent states, ``is_init``, ``prev_action``).
    """

    def __init__(
        self,
        env_factory: Callable,
        *,
        episodes: int = 10,
        every: int = 1,
        seed: int = 10_000,
        max_steps: int | None = None,
        deterministic: bool = True,
        env_id: str | None = None,
        score_reference: tuple[float, float] | None = None,
    ):
        if isinstance(env_factory, str) or not callable(env_factory):
            raise TypeError(
                f"Evaluation needs an env factory (a callable returning an env), got "
                f"{env_factory!r}; e.g. torchrl_maple.evaluation.gym_env_factory('Hopper-v5')"
            )
        _check_every("evaluation", every)
        if episodes < 1:
            raise ValueError(f"evaluation needs episodes >= 1, got {episodes}")
        self.env_factory, self.episodes, self.every = env_factory, episodes, every
        self.seed, self.max_steps, self.deterministic = seed, max_steps, deterministic
        self.env_id, self._env = env_id, None
        self.score_reference = score_reference  # (random, expert): the dataset's, not D4RL's

    def register(self, trainer, name: str = "evaluation") -> None:
        self.trainer = trainer
        trainer.register_op("post_steps", self)
        trainer.register_op("shutdown", self.close)
        trainer.register_module(name, self)

    def evaluate(self) -> dict:
        """One evaluation of the trainer's policy now (``evaluate``'s result)."""
        if self._env is None:
            states = getattr(self.trainer, "policy_recurrent_states", {})
            self._env = make_eval_env(self.env_factory, states)
        return evaluate(
            self.trainer.policy,
            self._env,
            self.episodes,
            seed=self.seed,
            max_steps=self.max_steps,
            deterministic=self.deterministic,
            env_id=self.env_id,
            score_reference=self.score_reference,
        )

    def __call__(self) -> None:
        trainer = self.trainer
        if not trainer.is_due(self.every):
            return
        t0 = time.perf_counter()
        out = self.evaluate()
        trainer.metrics["eval/return"] = out["return"]
        trainer.metrics["eval/return_std"] = out["return_std"]
        trainer.metrics["eval/normalized_score"] = out["normalized_score"]
        trainer.phase_seconds["evaluation"] += time.perf_counter() - t0

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        return None


class LogMetrics(TrainerHookBase):
    """Log each epoch's numeric metrics and phase times to a TorchRL logger (step = epoch).

    On resume, :meth:`rewind` drops the CSV rows of epochs after the checkpoint (they are run
    again), so that no epoch appears twice; scalars under ``keep_prefixes`` (the world model's,
    logged once before policy training) are kept.
    """

    def __init__(self, logger, keep_prefixes: tuple[str, ...] = ("world_model",)):
        self.logger = logger
        self.keep_prefixes = keep_prefixes

    def rewind(self, epoch: int) -> int:
        """Delete the CSV logger's rows with step > ``epoch``; returns how many were dropped."""
        return drop_csv_rows_after(self.logger, epoch, keep_prefixes=self.keep_prefixes)

    def register(self, trainer, name: str = "log_metrics") -> None:
        self.trainer = trainer
        trainer.register_op("epoch_end", self)
        trainer.register_module(name, self)

    def __call__(self) -> None:
        trainer = self.trainer
        for name, value in trainer.metrics.items():
            if name != "epoch" and isinstance(value, (int, float)):
                self.logger.log_scalar(name, float(value), step=trainer.epoch)
        for name, value in trainer.phase_seconds.items():
            self.logger.log_scalar(f"time/{name}", value, step=trainer.epoch)

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        return None


class Checkpointing(TrainerHookBase):
    """Atomic, checksummed checkpoints every ``every`` epochs (and after the last); ``resume``
    continues strictly.

    A resume refuses a config (``config``, and the trainer's own ``config`` entry) that differs
    from the checkpoint's, except entries that cannot change the result (``progress``, the
    logger, a larger number of epochs, ...:
    :data:`~torchrl_maple.checkpoint.RESUME_SAFE_KEYS`); it logs "resumed from epoch N",
    removes the temporary files left by a killed writer and rewinds the registered modules with
    a ``rewind(epoch)`` method (the CSV logs), so that no epoch is logged twice.

    Args:
        directory: where ``checkpoint.pt`` (the latest) is written.
        every: epochs between checkpoints.
        keep_all: also keep ``checkpoint_{epoch:04d}.pt`` of every checkpointed epoch.
        resume: at setup, restore ``directory/checkpoint.pt`` if it exists.
        config: anything JSON-like (e.g. the hydra config) stored alongside (``run_config``).
    """

    def __init__(
        self,
        directory: str,
        *,
        every: int = 10,
        keep_all: bool = False,
        resume: bool = False,
        config: dict | None = None,
    ):
        _check_every("checkpoint", every)
        self.directory, self.every, self.keep_all = os.fspath(directory), every, keep_all
        self.resume, self.config = resume, config
        self.resumed_from: str | None = None

    def register(self, trainer, name: str = "checkpointing") -> None:
        self.trainer = trainer
        trainer.register_op("setup", self.maybe_resume)
        trainer.register_op("checkpoint", self)
        trainer.register_module(name, self)

    def maybe_resume(self) -> None:
        if not self.resume:
            return
        trainer = self.trainer
        for folder in (self.directory, getattr(trainer, "output_dir", None)):
            if folder is not None:
                remove_stale_tmp(folder)
        path = latest_checkpoint(self.directory)
        if path is not None:
            self.check_resume(path)
            load_trainer(trainer, path)
            self.resumed_from = trainer.last_checkpoint = path
            log.info("resumed from epoch %d (%s)", trainer.epoch, path)
        for module in list(getattr(trainer, "_modules", {}).values()):
            rewind = getattr(module, "rewind", None)
            if callable(rewind):
                rewind(trainer.epoch)

    def check_resume(self, path: str) -> None:
        """The checkpoint at ``path`` may be resumed with this run's config (else ConfigError)."""
        state = load_checkpoint(path, self.trainer.kind)
        epoch = int(state["epoch"])
        if self.config is not None:
            check_resume_config(
                state.get("run_config"), self.config, checkpoint_epoch=epoch, path=path
            )
        current = self.trainer.checkpoint_state().get("config")
        if isinstance(current, dict):
            check_resume_config(
                state.get("config"),
                current,
                checkpoint_epoch=epoch,
                epochs_key="epochs",
                safe=(),
                path=path,
            )

    def __call__(self) -> None:
        trainer = self.trainer
        if not trainer.is_due(self.every):
            return
        extra = {"run_config": self.config}
        latest = save_trainer(trainer, os.path.join(self.directory, LATEST), extra)
        trainer.last_checkpoint = f"{latest} (epoch {trainer.epoch})"
        if self.keep_all:
            name = f"checkpoint_{trainer.epoch:04d}.pt"
            save_trainer(trainer, os.path.join(self.directory, name), extra)

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        return None
