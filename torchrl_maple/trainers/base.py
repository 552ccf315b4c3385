"""``OfflineTrainer``: the base of every offline trainer here, a TorchRL ``Trainer``.

One *epoch* is one iteration of :class:`torchrl.trainers.Trainer`'s loop: the collector yields a
batch (MAPLE/MOPO: one round of imagined rollouts from a TorchRL collector over the model env;
offline-only algorithms: nothing to collect, :class:`EpochClock`), ``steps_per_epoch``
optimisation steps run (TorchRL's ``DefaultOptimizationStepper``, target updates by
``TargetNetUpdaterHook``), then the epoch's ops. Everything is an op on a *named stage*
(``register_op(stage, op)``; ops of one stage run in registration order):

==================== =========================================================================
stage                what runs there
==================== =========================================================================
``setup``            before the first epoch (resume, first hidden-state inference)
``batch_process``    the collected batch (MAPLE: rollout -> model pool)
``process_optim_batch``  the training batch of each step (default: ``sample_batch()``)
``post_optim``       after each step (target networks)
``post_steps``       after the epoch's steps: the epoch counter, then hidden-state refresh and
                     evaluation (:class:`~torchrl_maple.trainers.Evaluation`)
``post_steps_log``   custom per-epoch ops ``op(batch) -> dict | None``; a returned dict joins
                     the epoch's metrics (after evaluation, before logging and checkpoints)
``epoch_end``        the metrics are final: logging (:class:`LogMetrics`)
``checkpoint``       checkpoints (:class:`~torchrl_maple.trainers.Checkpointing`)
``shutdown``         after the last epoch
==================== =========================================================================

``epoch_end`` and ``checkpoint`` are this class's own stages, run where TorchRL's loop calls
``save_trainer`` (the end of each iteration). ``summary.json`` keeps the learning curve
(``last_return``, ``best_return``, ``best_epoch``, ``curve``, ``seconds`` per phase, ...).
"""

from __future__ import annotations

import os
import random
import time
from collections.abc import Callable, Iterable

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.trainers import Trainer
from torchrl.trainers.trainers import DefaultOptimizationStepper, TargetNetUpdaterHook
from tqdm.auto import tqdm

from torchrl_maple.errors import CheckpointError, NonFiniteError
from torchrl_maple.io import atomic_write_json

OWN_STAGES = ("epoch_end", "checkpoint")


class EpochClock:
    """The "collector" of a trainer with nothing to collect: one empty batch per epoch.

    TorchRL's ``Trainer`` loop iterates a collector; an offline algorithm without a model env has
    no env to collect from, so this minimal iterator stands in (one frame per epoch).
    """

    init_random_frames = 0

    def __iter__(self):
        while True:
            yield TensorDict(batch_size=[1])

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        return seed

    def shutdown(self) -> None:
        return None


class OfflineTrainer(Trainer):
    """Epochs of (collection) -> ``steps_per_epoch`` updates -> named-stage ops, on TorchRL.

    Args:
        loss_module: a TorchRL ``LossModule`` (its ``loss_*`` entries are summed and optimised).
        optimizer: one optimizer over every trained parameter (param groups allowed).
        sample_batch: ``() -> TensorDict``, the batch of one optimisation step.
        epochs, steps_per_epoch: the schedule.
        collector: a TorchRL collector yielding one batch per epoch (``None``:
            :class:`EpochClock`); ``frames_per_epoch`` its batch size.
        target_net_updater: e.g. ``SoftUpdate`` (stepped after every optimisation step).
        policy: the deployable policy (evaluation, checkpoints of the policy).
        hooks: objects with ``register(trainer)`` (e.g. :class:`Evaluation`), registered in order.
        output_dir: where ``summary.json`` goes.
        progress: a tqdm bar over epochs.
        name: the bar's label and the checkpoint kind.
    """

    kind = "offline"
    collect_phase, update_phase = "collection", "updates"
    """Names of the phases timed by the base in ``phase_seconds`` (and ``summary["seconds"]``)."""

    def __init__(
        self,
        *,
        loss_module,
        optimizer: torch.optim.Optimizer,
        sample_batch: Callable[[], TensorDictBase],
        epochs: int,
        steps_per_epoch: int,
        collector=None,
        frames_per_epoch: int = 1,
        target_net_updater=None,
        policy=None,
        hooks: Iterable = (),
        output_dir: str | None = None,
        progress: bool = True,
        name: str | None = None,
    ):
        super().__init__(
            collector=collector if collector is not None else EpochClock(),
            total_frames=epochs * frames_per_epoch,
            frame_skip=1,
            optim_steps_per_batch=steps_per_epoch,
            loss_module=loss_module,
            optimizer=optimizer,
            optimization_stepper=DefaultOptimizationStepper(),
            clip_grad_norm=False,
            progress_bar=False,
            log_interval=0,
            auto_log_optim_steps=False,
        )
        self.epochs, self.steps_per_epoch = epochs, steps_per_epoch
        self.frames_per_epoch = frames_per_epoch
        self.sample_batch, self.policy = sample_batch, policy
        self.output_dir, self.progress, self.name = output_dir, progress, name or self.kind
        self.epoch, self.history, self.metrics = 0, [], {}
        self.last_checkpoint: str | None = None
        """Set by the checkpoint hook: the latest checkpoint written (or resumed from)."""
        self._finite: list[torch.Tensor] = []  # per step: is each loss finite (no sync)
        self.phase_seconds = {self.collect_phase: 0.0, self.update_phase: 0.0, "evaluation": 0.0}
        self.resumed_seconds = 0.0
        """Wall-clock seconds of the training loops of the earlier processes of this run (read
        from the checkpoint it resumed from; 0 for a fresh run)."""
        self._loop_t0: float | None = None
        self._own_ops = {stage: [] for stage in OWN_STAGES}
        self._setup_done, self._bar, self._t_mark = False, None, None
        self.register_op("process_optim_batch", self._next_batch)
        if target_net_updater is not None:
            self.target_net_updater = target_net_updater
            self.register_op("post_optim", TargetNetUpdaterHook(target_net_updater))
        self.register_op("post_optim_complete_log", self._record_losses)
        self.register_op("post_steps", self._count_epoch)
        self.register_op("post_steps", self._check_finite)  # before evaluation and checkpoints
        for hook in hooks:
            self.add_hook(hook)

    # ------------------------------------------------------------------ stages
    def register_op(self, dest: str, op: Callable, **kwargs) -> None:
        """TorchRL's stages, plus ``epoch_end`` and ``checkpoint`` (see the module doc)."""
        if dest in OWN_STAGES:
            self._own_ops[dest].append((op, kwargs))
        else:
            super().register_op(dest, op, **kwargs)

    register_hook = register_op

    def add_hook(self, hook) -> None:
        """Register a hook object (anything with ``register(trainer)``)."""
        if not hasattr(hook, "register"):
            raise TypeError(
                f"{type(hook).__name__} has no register(trainer); register a plain callable "
                "with trainer.register_op(stage, op) instead"
            )
        hook.register(self)

    def _next_batch(self, batch: TensorDictBase) -> TensorDictBase:
        return self.sample_batch()

    def _record_losses(self, optim_steps: int, average_losses: TensorDictBase | None):
        if average_losses is not None:
            for key, value in average_losses.items():
                self.metrics[f"train/{key}"] = float(value.detach())
        return None

    def compute_loss(self, batch: TensorDictBase, method: str | None = None):
        """TorchRL's loss of one step; records whether each ``loss_*`` is finite (no sync)."""
        losses = super().compute_loss(batch, method)
        if method is not None or not isinstance(losses, TensorDictBase):
            return losses
        self.record_finite(losses)
        return losses

    def record_finite(self, losses: TensorDictBase) -> None:
        """Record whether each ``loss_*`` of one update is finite (no sync; checked after the
        epoch's steps). A stepper that computes its losses without :meth:`compute_loss` (the
        baselines' ``SequentialOptimizationStepper``) calls it with the update's losses."""
        names = [k for k in losses.keys() if isinstance(k, str) and k.startswith("loss")]
        self._loss_names = names
        self._finite.append(torch.stack([losses[k].detach().isfinite().all() for k in names]))

    def _check_finite(self) -> None:
        """After the epoch's steps (one sync), before any evaluation or checkpoint: a NaN/inf
        loss stops training with an error naming the loss and the update."""
        if not self._finite:
            return
        finite, self._finite = torch.stack(self._finite), []
        if bool(finite.all()):
            return
        step, col = (int(i) for i in torch.nonzero(~finite)[0])
        epoch = self.epoch  # already counted
        update = (epoch - 1) * self.steps_per_epoch + step + 1
        raise NonFiniteError(
            f"{self._loss_names[col]} became NaN or inf at update {update} (epoch {epoch}, "
            f"step {step + 1} of {self.steps_per_epoch}); training stopped, the last good "
            f"checkpoint is {self.last_checkpoint or 'none (no checkpoint written yet)'}",
            "lower the learning rate (trainer.lr), check the dataset's scale (rewards, "
            "observations), or resume from that checkpoint in a new run with other settings",
        )

    def _count_epoch(self) -> None:
        self.epoch += 1
        if self.epoch >= self.epochs:
            self.request_stop("all epochs done")

    def _log(self, log_pbar: bool = False, **kwargs) -> None:
        """Values that ops return (``post_steps_log``) join the epoch's metrics."""
        for key, value in kwargs.items():
            self.metrics[key] = float(value) if isinstance(value, torch.Tensor) else value

    def is_due(self, every: int) -> bool:
        """True at epochs ``every, 2 every, ...`` and at the last epoch."""
        return self.epoch % every == 0 or self.epoch >= self.epochs

    # ------------------------------------------------------------------ loop
    def train(self) -> dict:
        """Run the remaining epochs; returns the summary (also ``output_dir/summary.json``)."""
        self._setup_hook()
        self._setup_done = True
        self.collected_frames = self.epoch * self.frames_per_epoch
        self._bar = tqdm(
            total=self.epochs,
            initial=self.epoch,
            desc=self.name,
            unit="epoch",
            disable=not self.progress,
        )
        self.metrics = {"epoch": self.epoch + 1}
        self._t_mark = self._loop_t0 = time.perf_counter()
        try:
            if self.epoch < self.epochs:
                self._stop_training = False
                super().train()
        except NonFiniteError as err:
            self.epoch -= 1  # the failed epoch does not count
            self.write_summary(stopped=str(err))  # strict JSON; the last checkpoint is kept
            raise
        finally:
            self._bar.close()
        return self.write_summary()

    def _setup_hook(self) -> None:
        if not self._setup_done:
            super()._setup_hook()

    def _process_batch_hook(self, batch: TensorDictBase) -> TensorDictBase:
        out = super()._process_batch_hook(batch)
        now = time.perf_counter()
        self.phase_seconds[self.collect_phase] += now - self._t_mark
        self._t_mark = now
        return out

    def optim_steps(self, batch: TensorDictBase) -> None:
        t0 = time.perf_counter()
        super().optim_steps(batch)
        self.phase_seconds[self.update_phase] += time.perf_counter() - t0

    def save_trainer(self, force_save: bool = False) -> None:
        """TorchRL calls this at the end of every iteration: the epoch ends here."""
        self.history.append(self.metrics)
        for op, kwargs in self._own_ops["epoch_end"]:
            op(**kwargs)
        for op, kwargs in self._own_ops["checkpoint"]:
            op(**kwargs)
        self._bar.update(1)
        self._bar.set_postfix(_postfix(self.metrics), refresh=False)
        self.metrics = {"epoch": self.epoch + 1}
        self._t_mark = time.perf_counter()

    def training_seconds(self) -> float:
        """Wall-clock seconds in :meth:`train` over every process of this run (resumes summed)."""
        now = 0.0 if self._loop_t0 is None else time.perf_counter() - self._loop_t0
        return self.resumed_seconds + now

    # ------------------------------------------------------------------ state
    def checkpoint_state(self) -> dict:
        """What a checkpoint of this trainer holds (subclasses add their own entries)."""
        return {
            "epoch": self.epoch,
            "loss": self.loss_module.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "history": list(self.history),
            "phase_seconds": dict(self.phase_seconds),
            "training_seconds": self.training_seconds(),
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy": np.random.get_state(),
                "python": random.getstate(),
            },
        }

    def restore(self, state: dict, path: str = "checkpoint") -> None:
        """Restore what :meth:`checkpoint_state` wrote."""
        try:
            self.loss_module.load_state_dict(state["loss"])
            if "optimizer" in state:
                self.optimizer.load_state_dict(state["optimizer"])
            else:  # a checkpoint of the earlier trainer: one optimizer per parameter group
                names = [group.get("name") for group in self.optimizer.param_groups]
                merged = merge_optimizer_states(state["optimizers"], names)
                self.optimizer.load_state_dict(merged)
        except (RuntimeError, KeyError, ValueError, TypeError) as err:
            reason = str(err).splitlines()[0][:200]
            raise CheckpointError(
                path,
                f"does not fit these networks (another algo or other dims?): {reason}",
                "resume with the config that wrote it, or use another checkpoint_dir",
            ) from None
        self.epoch = int(state["epoch"])
        self.history = list(state["history"])
        self.phase_seconds.update(state["phase_seconds"])
        # a checkpoint written before the loop's time was kept: its phases are a lower bound
        self.resumed_seconds = float(
            state.get("training_seconds", sum(state["phase_seconds"].values()))
        )
        rng = state["rng"]
        torch.set_rng_state(rng["torch"])
        np.random.set_state(rng["numpy"])
        random.setstate(rng["python"])

    # ------------------------------------------------------------------ results
    def summary(self) -> dict:
        scores = [
            (
                m["epoch"],
                m.get("eval/normalized_score"),
                m.get("eval/return"),
                m.get("eval/return_std"),
            )
            for m in self.history
            if "eval/return" in m
        ]
        seconds = {**self.phase_seconds, "training": self.training_seconds()}
        out = {"epochs": self.epoch, "seconds": seconds}
        if scores:
            best = max(scores, key=lambda s: s[2])
            out.update(
                last_return=scores[-1][2],
                last_normalized_score=scores[-1][1],
                best_return=best[2],
                best_normalized_score=best[1],
                best_epoch=best[0],
                curve=[
                    {"epoch": e, "return": r, "return_std": sd, "normalized_score": s}
                    for e, s, r, sd in scores
                ],
            )
        return out

    def write_summary(self, **extra) -> dict:
        """The summary (plus ``extra`` entries), also written to ``summary.json`` (strict)."""
        summary = {**self.summary(), **extra}
        if self.output_dir is not None:
            atomic_write_json(summary, os.path.join(self.output_dir, "summary.json"), indent=2)
        return summary


def merge_optimizer_states(states: dict, names: list) -> dict:
    """One optimizer's ``state_dict`` from per-group ones (``{name: state_dict}``), in the order
    of ``names``: what one Adam over param groups holds after the same steps."""
    missing = [n for n in names if n not in states]
    if missing:
        raise ValueError(f"the checkpoint has no optimizer state for {missing}")
    merged, groups, offset = {}, [], 0
    for name in names:
        sd = states[name]
        for index, value in sd["state"].items():
            merged[int(index) + offset] = value
        for group in sd["param_groups"]:
            groups.append({**group, "name": name, "params": [p + offset for p in group["params"]]})
            offset += len(group["params"])
    return {"state": merged, "param_groups": groups}


def _postfix(metrics: dict) -> dict:
    names = {
        "eval/return": "ret",
        "eval/normalized_score": "score",
        "rollout/penalty": "pen",
        "train/q_value": "Q",
        "train/alpha": "alpha",
    }
    return {short: f"{metrics[k]:.3g}" for k, short in names.items() if metrics.get(k) is not None}
