"""Offline training of the model-free baselines (IQL, CQL, TD3+BC, BC) on the package's
:class:`~torchrl_maple.trainers.OfflineTrainer` base (a ``torchrl.trainers.Trainer``).

An epoch is ``eval_every`` gradient updates on uniform batches of a TorchRL
``TensorDictReplayBuffer`` holding the whole :class:`~torchrl_maple.data.OfflineDataset`
(nothing is collected: the base's ``EpochClock``), then MAPLE's
:class:`~torchrl_maple.trainers.Evaluation` in the real env (the same deterministic deployment and
seeds), :class:`~torchrl_maple.trainers.LogMetrics` to a TorchRL logger and an atomic
:class:`~torchrl_maple.trainers.Checkpointing` checkpoint (kind = the algo), from which a killed
run resumes. One Adam holds a parameter group per :class:`OptimGroup` (its own lr); a group that
is not due at a step (TD3+BC's delayed actor) contributes its terms detached, so its parameters
get no gradient and Adam leaves them alone. A baseline whose reference steps its groups in turn
(``Baseline.step_order``: TD3+BC, critic then actor) runs :class:`SequentialOptimizationStepper`.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule
from torchrl.trainers.trainers import OptimizationStepper

from torchrl_maple import keys as K
from torchrl_maple.baselines.budget import maple_schedule
from torchrl_maple.baselines.losses import Baseline
from torchrl_maple.baselines.rewards import normalized_rewards, reward_scale
from torchrl_maple.data import OfflineDataset, dataset_reference, make_transition_buffer
from torchrl_maple.data.checks import check_dataset_env, check_env_id
from torchrl_maple.errors import ArgumentTypeError, ConfigError, DatasetError
from torchrl_maple.evaluation import gym_env_factory
from torchrl_maple.ranges import positive_int
from torchrl_maple.trainers import Checkpointing, Evaluation, LogMetrics, OfflineTrainer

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
    """Schedule of a baseline run: ``updates`` steps, an evaluation every ``eval_every``."""

    updates: int = 1_000_000
    batch_size: int = 256
    eval_every: int = 5000
    eval_episodes: int = 10
    eval_max_steps: int | None = None
    eval_seed: int = 10_000
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("updates", "batch_size", "eval_every", "eval_episodes"):
            positive_int(f"OfflineConfig.{name}", getattr(self, name))


class GroupedLoss(LossModule):
    """A baseline's TorchRL loss as ``loss_<group>`` entries (the sums of each group's terms).

    Terms outside the groups (CQL's ``loss_actor_bc``) are dropped; other scalars are kept for
    logging. A group not due at the current step (``step % every``) is not computed when the
    baseline names a method per group (``Baseline.group_methods``, TD3+BC's ``actor_loss``,
    as the reference computes its actor loss only when it steps the actor): its entries repeat
    their last values, detached. ``lazy=False`` (the earlier path, kept for the bench) computes
    every group at every step and detaches the ones not due.
    """

    def __init__(self, baseline: Baseline, lazy: bool = True):
        super().__init__()
        self.inner = baseline.loss
        self.groups = baseline.groups
        self.methods = dict(baseline.group_methods) if lazy else {}
        self.step = 1
        self._last: dict[str, torch.Tensor] = {}

    def _due(self, group) -> bool:
        return self.step % group.every == 0

    def due(self, name: str) -> bool:
        """Whether group ``name`` steps at the current update (``step % every == 0``)."""
        return self._due(self.groups[name])

    def _inner_terms(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        """The terms of the groups due now, or of all groups (one call of the loss)."""
        due = [n for n, g in self.groups.items() if self._due(g)]
        if not self.methods or len(due) == len(self.groups) or not self._last:
            return dict(self.inner(tensordict).items())
        out = {}
        for name in due:
            out.update(self._method_terms(name, tensordict))
        return out

    def _method_terms(self, name: str, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        """Group ``name``'s term and metadata from its own method (``Baseline.group_methods``)."""
        value, metadata = getattr(self.inner, self.methods[name])(tensordict)
        return {self.groups[name].terms[0]: value, **metadata}

    @staticmethod
    def _scalars(out: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The scalar entries that are not loss terms, detached (kept for logging)."""
        return {
            k: v.detach() for k, v in out.items() if not k.startswith("loss") and v.numel() == 1
        }

    def forward_group(self, name: str, tensordict: TensorDictBase) -> TensorDict:
        """Group ``name``'s loss alone, through its method (``Baseline.group_methods``): the
        ``loss_<name>`` to step on, with the group's scalar metadata; the values are kept
        (detached) as the group's last ones."""
        if name not in self.methods:
            raise ConfigError(
                "GroupedLoss.forward_group",
                name,
                "this group has no loss method of its own (Baseline.group_methods: "
                f"{sorted(self.methods)})",
                "name the group's method in Baseline.group_methods and build GroupedLoss with "
                "lazy=True",
            )
        out = self._method_terms(name, tensordict)
        loss = sum(out[t] for t in self.groups[name].terms)
        result = {f"loss_{name}": loss, **self._scalars(out)}
        self._last.update((k, v.detach()) for k, v in result.items())
        return TensorDict(result, [])

    def computed(self, name: str) -> bool:
        """Whether group ``name``'s loss has a value yet (computed at least once)."""
        return f"loss_{name}" in self._last

    def last(self) -> TensorDict:
        """The latest value of every entry, detached (what an update logs)."""
        return TensorDict(dict(self._last), [])

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        out = self._inner_terms(tensordict)
        result = {}
        for name, group in self.groups.items():
            if not all(t in out for t in group.terms):  # not computed: its last value
                result[f"loss_{name}"] = self._last[f"loss_{name}"]
                continue
            value = sum(out[t] for t in group.terms)
            result[f"loss_{name}"] = value if self._due(group) else value.detach()
        result.update(self._scalars(out))
        if self.methods:
            self._last.update((k, v.detach()) for k, v in result.items())
            result = {**self._last, **result}
        return TensorDict(result, [])


def summed_losses(losses) -> torch.Tensor:
    """The sum of the ``loss_*`` entries of ``losses`` (what one optimiser step descends)."""
    return sum(v for k, v in losses.items() if k.startswith("loss"))


class LeanOptimizationStepper(OptimizationStepper):
    """TorchRL's ``DefaultOptimizationStepper`` step without its global gradient norm, whose
    ``float()`` synchronises every update (the references compute none): the loss's
    ``loss_*`` entries summed, backward, ``optimizer.step()``, ``zero_grad()``; returns the
    losses detached."""

    def step(self, trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        losses = trainer.compute_loss(sub_batch)
        summed_losses(losses).backward()
        trainer.optimizer.step()
        trainer.optimizer.zero_grad()
        return losses.detach()


class SequentialOptimizationStepper(OptimizationStepper):
    """One update as the reference runs it: the groups of ``order`` in turn, each due one on its
    own loss (:meth:`GroupedLoss.forward_group`), backward, ``optimizer.step()`` and
    ``zero_grad()``, so that a later group reads the parameters an earlier one has just stepped.

    TD3+BC (``order = ("qvalue", "actor")``): the critic steps at every update, then on the
    actor's steps the actor's loss is computed against the updated critic, as in Fujimoto &
    Gu's ``TD3_BC.train``. One Adam holds every group: a step after a group's backward moves only
    that group, as the others' gradients are ``None``. A group not yet computed when the first
    update logs (the delayed actor at update 1) is evaluated once without a gradient, for the
    record. Returns every entry's latest value, detached, after handing them to the trainer's
    ``record_finite`` (a NaN or inf loss stops training, as with the one-step update).
    """

    def __init__(self, grouped: GroupedLoss, order: tuple[str, ...]):
        if sorted(order) != sorted(grouped.groups):
            raise ConfigError(
                "Baseline.step_order",
                tuple(order),
                f"must name each group once ({sorted(grouped.groups)})",
                "list every group of the baseline exactly once, in the reference's order",
            )
        self.grouped, self.order = grouped, tuple(order)

    def step(self, trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        grouped = self.grouped
        for name in self.order:
            if grouped.due(name):
                grouped.forward_group(name, sub_batch)[f"loss_{name}"].backward()
                trainer.optimizer.step()
                trainer.optimizer.zero_grad()
            elif not grouped.computed(name):
                with torch.no_grad():
                    grouped.forward_group(name, sub_batch)
        losses = grouped.last()
        trainer.record_finite(losses)  # the trainer's NaN/inf check, as compute_loss does
        return losses


def check_baseline_inputs(dataset, baseline, config, env_id) -> None:
    """What :class:`BaselineTrainer` is given, checked before any work: the types, the data's
    sizes against the baseline's networks, and the data against the env it is deployed in
    (sizes and action bounds; :func:`~torchrl_maple.data.checks.check_dataset_env`)."""
    for name, value, kind in (
        ("dataset", dataset, OfflineDataset),
        ("baseline", baseline, Baseline),
        ("config", config, OfflineConfig),
    ):
        if not isinstance(value, kind):
            raise ArgumentTypeError(
                name,
                type(value).__name__,
                f"must be of type {kind.__name__}",
                f"pass an instance of {kind.__name__}",
            )
    where = dataset.path or "dataset"
    for key, got, want in (
        ("observations", dataset.observation_dim, baseline.obs_dim),
        ("actions", dataset.action_dim, baseline.action_dim),
    ):
        if want is not None and got != want:
            raise DatasetError(
                where,
                key,
                f"dimension {got} does not fit the {baseline.name} networks (built for {want})",
                "build the baseline with make_baseline(name, dataset.observation_dim, "
                "dataset.action_dim, ...)",
            )
    check_env_id("env_id", env_id, optional=False)
    check_dataset_env(dataset, env_id, allow_env_mismatch=True)


class BaselineTrainer(OfflineTrainer):
    """Train a :class:`Baseline` on ``dataset`` for ``config.updates`` gradient steps.

    Args:
        dataset: the offline data.
        baseline: from :func:`~torchrl_maple.baselines.make_baseline`.
        config: an :class:`OfflineConfig` (``updates`` a multiple of ``eval_every``, or less).
        env_id: the real env to deploy in (a gymnasium id or a D4RL-style name).
        logger: a TorchRL logger, or ``None``.
        checkpoint_dir: where ``checkpoint.pt`` goes after every evaluation (``None``: none).
        resume: restore ``checkpoint_dir/checkpoint.pt`` first when it exists; with
            ``run_config``, a checkpoint written under another config is refused (strict).
        run_config: the run's config (plain, JSON-like), kept in every checkpoint as
            ``run_config`` and checked on resume (``Checkpointing(config=...)``).
    """

    def __init__(
        self,
        dataset: OfflineDataset,
        baseline: Baseline,
        config: OfflineConfig,
        env_id: str,
        *,
        logger=None,
        checkpoint_dir: str | os.PathLike | None = None,
        resume: bool = False,
        progress: bool = True,
        run_config: dict | None = None,
    ):
        check_baseline_inputs(dataset, baseline, config, env_id)
        self.kind = baseline.name
        self.config, self.baseline, self.env_id = config, baseline, env_id
        sched = maple_schedule(config.updates, config.eval_every, config.eval_every)
        torch.manual_seed(config.seed)
        data = dataset.data.select(*BATCH_KEYS)
        self.reward_scale = 1.0
        if baseline.hparams.get("normalize_reward"):  # IQL paper / CORL modify_reward
            self.reward_scale = reward_scale(dataset.data)
            data = normalized_rewards(data, self.reward_scale)
        buffer = make_transition_buffer(data, config.batch_size)
        groups = [{"params": g.params, "lr": g.lr} for g in baseline.groups.values()]
        optimizer = torch.optim.Adam(groups)
        hooks = [
            Evaluation(
                gym_env_factory(env_id, num_envs=config.eval_episodes),
                episodes=config.eval_episodes,
                every=1,
                seed=config.eval_seed,
                max_steps=config.eval_max_steps,
                env_id=env_id,
                score_reference=dataset_reference(dataset.metadata),
            )
        ]
        if checkpoint_dir is not None:
            hooks.append(
                Checkpointing(os.fspath(checkpoint_dir), every=1, resume=resume, config=run_config)
            )
        if logger is not None:
            hooks.append(LogMetrics(logger))
        self.grouped = GroupedLoss(baseline)
        super().__init__(
            loss_module=self.grouped,
            optimizer=optimizer,
            sample_batch=buffer.sample,
            epochs=sched["epochs"],
            steps_per_epoch=sched["steps_per_epoch"],
            policy=baseline.policy,
            hooks=hooks,
            progress=progress,
            name=baseline.name,
        )
        self.optimization_stepper = (
            SequentialOptimizationStepper(self.grouped, baseline.step_order)
            if baseline.step_order
            else LeanOptimizationStepper()
        )
        self.buffer, self.updates = buffer, 0
        total = config.updates
        cosine = [n in baseline.cosine_groups for n in baseline.groups]
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            optimizer, [_cosine(total) if c else _constant for c in cosine]
        )
        self.register_op("process_optim_batch", self._mark_step)
        self.register_op("post_optim", self._after_step)

    def _mark_step(self, batch: TensorDictBase) -> TensorDictBase:
        self.grouped.step = self.updates + 1
        return batch

    def _after_step(self) -> None:
        self.updates += 1
        updater = self.baseline.target_updater
        if updater is not None and self.updates % self.baseline.target_every == 0:
            updater.step()
        self.scheduler.step()

    def checkpoint_state(self) -> dict:
        return {
            **super().checkpoint_state(),
            "updates": self.updates,
            "scheduler": self.scheduler.state_dict(),
        }

    def restore(self, state: dict, path: str = "checkpoint") -> None:
        super().restore(state, path)
        self.updates = int(state["updates"])
        self.scheduler.load_state_dict(state["scheduler"])

    def summary(self) -> dict:
        """The base's summary (``last_*``, ``best_*``, ``curve``) with ``updates`` per point."""
        out = super().summary()
        for point in out.get("curve", []):
            point["updates"] = point["epoch"] * self.steps_per_epoch
        out.update(updates=self.updates, config=asdict(self.config), hparams=self.baseline.hparams)
        return out


def _constant(step: int) -> float:
    return 1.0


def _cosine(total: int):
    """``CosineAnnealingLR(T_max=total)``'s factor as a ``LambdaLR`` function (CORL's IQL)."""

    def factor(step: int) -> float:
        return 0.5 * (1.0 + math.cos(math.pi * min(step, total) / total))

    return factor
