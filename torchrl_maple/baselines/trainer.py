"""Offline training loop of the model-free baselines (IQL, CQL, TD3+BC, BC).

Transitions are sampled uniformly from a TorchRL ``TensorDictReplayBuffer`` holding the whole
:class:`~torchrl_maple.data.OfflineDataset`; each update steps every optimizer group that is due
on the sum of its loss terms, then the target networks. Every ``eval_every`` updates the policy
is deployed in the real env with MAPLE's evaluation (:func:`evaluate_policy`, deterministic
actions, the same seeds), the metrics go to a TorchRL logger, and an atomic checkpoint is
written, from which a killed run resumes. ``summary()`` has the keys of MAPLE's summary.
"""

from __future__ import annotations

import math
import os
import random
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
from tqdm import tqdm

from torchrl_maple import keys as K
from torchrl_maple.baselines.losses import Baseline
from torchrl_maple.data import OfflineDataset, make_transition_buffer
from torchrl_maple.evaluation import evaluate_policy
from torchrl_maple.io import atomic_torch_save

CHECKPOINT_FORMAT = "torchrl_maple.offline_checkpoint/1"
BATCH_KEYS = (
    K.OBSERVATION,
    K.ACTION,
    K.NEXT_OBSERVATION,
    K.NEXT_REWARD,
    K.NEXT_DONE,
    K.NEXT_TERMINATED,
)


@dataclass
class OfflineConfig:
    """Schedule of an offline run; an evaluation ``epoch`` is ``eval_every`` updates."""

    updates: int = 1_000_000
    batch_size: int = 256
    eval_every: int = 5000
    eval_episodes: int = 10
    eval_max_steps: int | None = None
    eval_seed: int = 10_000
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("updates", "batch_size", "eval_every", "eval_episodes"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"OfflineConfig.{name} must be a positive int, got {value!r}")


class OfflineTrainer:
    """Train a :class:`Baseline` on ``dataset`` for ``config.updates`` gradient steps.

    Args:
        dataset: the offline data.
        baseline: from :func:`~torchrl_maple.baselines.make_baseline`.
        config: an :class:`OfflineConfig`.
        env_id: the real env to deploy in (a gymnasium id or a D4RL-style name).
        logger: a TorchRL logger (``log_scalar(name, value, step)``), or ``None``.
        checkpoint_path: where the latest checkpoint goes (``None``: no checkpoints).
        resume: restore ``checkpoint_path`` first when it exists.
    """

    def __init__(
        self,
        dataset: OfflineDataset,
        baseline: Baseline,
        config: OfflineConfig,
        env_id: str,
        *,
        logger=None,
        checkpoint_path: str | os.PathLike | None = None,
        resume: bool = False,
        progress: bool = True,
    ):
        self.config, self.baseline, self.env_id = config, baseline, env_id
        self.logger, self.progress = logger, progress
        self.checkpoint_path = None if checkpoint_path is None else os.fspath(checkpoint_path)
        torch.manual_seed(config.seed)
        np.random.seed(config.seed)
        random.seed(config.seed)
        data = dataset.data.select(*BATCH_KEYS)
        self.buffer = make_transition_buffer(data, config.batch_size)
        self.optimizers = {
            name: torch.optim.Adam(g.params, lr=g.lr) for name, g in baseline.groups.items()
        }
        self.schedulers = {
            name: torch.optim.lr_scheduler.CosineAnnealingLR(self.optimizers[name], config.updates)
            for name in baseline.cosine_groups
        }
        self.updates = 0
        self.history: list[dict] = []
        self.seconds = {"updates": 0.0, "evaluation": 0.0}
        self.resumed_from = None
        if resume and self.checkpoint_path and os.path.isfile(self.checkpoint_path):
            self.load(self.checkpoint_path)

    # ---------------------------------------------------------------- updates
    def update(self, batch) -> dict[str, torch.Tensor]:
        """One gradient step of every due group on ``batch``; returns the detached terms."""
        out = self.baseline.loss(batch)
        step = self.updates + 1
        due = [n for n, g in self.baseline.groups.items() if step % g.every == 0]
        total = sum(out[t] for n in due for t in self.baseline.groups[n].terms)
        for name in due:
            self.optimizers[name].zero_grad(set_to_none=True)
        total.backward()
        for name in due:
            self.optimizers[name].step()
            if name in self.schedulers:
                self.schedulers[name].step()
        if self.baseline.target_updater is not None and step % self.baseline.target_every == 0:
            self.baseline.target_updater.step()
        self.updates = step
        return {k: v.detach() for k, v in out.items() if v.numel() == 1}

    def evaluate(self) -> dict:
        return evaluate_policy(
            self.baseline.policy,
            self.env_id,
            episodes=self.config.eval_episodes,
            seed=self.config.eval_seed,
            max_steps=self.config.eval_max_steps,
        )

    def _period(self, n: int) -> dict:
        t0 = time.perf_counter()
        totals: dict[str, torch.Tensor] = {}
        for _ in range(n):
            for k, v in self.update(self.buffer.sample()).items():
                totals[k] = totals.get(k, 0.0) + v
        self.seconds["updates"] += time.perf_counter() - t0
        return {f"train/{k}": float(v) / n for k, v in totals.items()}

    def train(self) -> dict:
        """Run updates ``self.updates .. config.updates``; returns :meth:`summary`."""
        cfg = self.config
        bar = tqdm(
            total=cfg.updates,
            initial=self.updates,
            desc=self.baseline.name,
            unit="upd",
            disable=not self.progress,
        )
        while self.updates < cfg.updates:
            n = min(cfg.eval_every - self.updates % cfg.eval_every, cfg.updates - self.updates)
            metrics = self._period(n)
            t0 = time.perf_counter()
            ev = self.evaluate()
            self.seconds["evaluation"] += time.perf_counter() - t0
            metrics.update(
                {
                    "eval/return": ev["return"],
                    "eval/return_std": ev["return_std"],
                    "eval/normalized_score": ev["normalized_score"],
                }
            )
            metrics = {"epoch": len(self.history) + 1, "updates": self.updates, **metrics}
            self.history.append(metrics)
            self._log(metrics)
            if self.checkpoint_path:
                self.save(self.checkpoint_path)
            bar.update(n)
            bar.set_postfix(ret=f"{ev['return']:.4g}", refresh=False)
        bar.close()
        return self.summary()

    def _log(self, metrics: dict) -> None:
        if self.logger is None:
            return
        for name, value in metrics.items():
            if (
                name not in ("epoch", "updates")
                and isinstance(value, float)
                and math.isfinite(value)
            ):
                self.logger.log_scalar(name, value, step=self.updates)

    # ---------------------------------------------------------------- state
    def state(self) -> dict:
        return {
            "format": CHECKPOINT_FORMAT,
            "algo": self.baseline.name,
            "updates": self.updates,
            "loss": self.baseline.loss.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "schedulers": {k: s.state_dict() for k, s in self.schedulers.items()},
            "history": list(self.history),
            "seconds": dict(self.seconds),
            "config": asdict(self.config),
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy": np.random.get_state(),
                "python": random.getstate(),
            },
        }

    def save(self, path) -> None:
        atomic_torch_save(self.state(), path)

    def load(self, path) -> None:
        state = torch.load(path, weights_only=False)
        if state.get("format") != CHECKPOINT_FORMAT or state.get("algo") != self.baseline.name:
            raise ValueError(
                f"{path} is not a {self.baseline.name} offline checkpoint "
                f"(format {state.get('format')!r}, algo {state.get('algo')!r}): delete it or "
                "run without resume"
            )
        self.baseline.loss.load_state_dict(state["loss"])
        for k, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][k])
        for k, s in self.schedulers.items():
            s.load_state_dict(state["schedulers"][k])
        self.updates, self.history = state["updates"], list(state["history"])
        self.seconds = dict(state["seconds"])
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
        self.resumed_from = os.fspath(path)

    def summary(self) -> dict:
        """MAPLE's summary keys (``last_*``, ``best_*``, ``curve``) plus ``updates``."""
        out = {
            "updates": self.updates,
            "epochs": len(self.history),
            "config": asdict(self.config),
            "seconds": dict(self.seconds),
            "hparams": self.baseline.hparams,
        }
        if self.history:
            best = max(self.history, key=lambda m: m["eval/return"])
            last = self.history[-1]
            out.update(
                last_return=last["eval/return"],
                last_normalized_score=last["eval/normalized_score"],
                best_return=best["eval/return"],
                best_normalized_score=best["eval/normalized_score"],
                best_epoch=best["epoch"],
                curve=[
                    {
                        "epoch": m["epoch"],
                        "updates": m["updates"],
                        "return": m["eval/return"],
                        "normalized_score": m["eval/normalized_score"],
                    }
                    for m in self.history
                ],
            )
        return out
