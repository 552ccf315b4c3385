"""The MAPLE/MOPO trainer's settings (``recipes/config/trainer``): batches, schedule, hooks."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_maple.configs.base import SectionConfig
from torchrl_maple.ranges import positive_int
from torchrl_maple.trainers.maple import check_schedule

__all__ = ["MapleTrainerConfig"]

TRAINER_INTS = ("refresh_every", "eval_every", "eval_episodes", "checkpoint_every")
"""The trainer's counts beside the schedule's (``trainers.maple.SCHEDULE_INTS``): integers
``>= 1`` (with the upper bounds of ``UPPER_BOUNDS``)."""


@dataclass
class MapleTrainerConfig(SectionConfig):
    """The trainer of MAPLE (with context) and MOPO (without): paper App. B, reference-notes
    section 4. Batches count segments of ``H`` steps (MOPO: transitions).

    ``instantiate(MapleTrainerConfig(...), _partial_=True)(dataset, world_model, env_id,
    model_env=ModelEnvConfig(...), loss=SequenceSACLossConfig(...))`` builds the trainer
    (:func:`~torchrl_maple.configs.build_maple_trainer`).
    """

    rollout_batch_size: int = 50_000
    """Start states per rollout round (one round per epoch)."""
    model_pool_size: int = 250_000
    """FIFO pool of imagined segments (5 rounds)."""
    batch_size: int = 256
    """Segments per SAC batch (MOPO: transitions)."""
    real_ratio: float = 0.05
    """Share of offline segments in each batch."""
    lr: float = 3e-4
    """Adam's learning rate of the actor, the critics and alpha."""
    tau: float = 5e-3
    """Soft update of the target critics."""
    steps_per_epoch: int = 1000
    epochs: int = 1000
    refresh_every: int = 4
    """Epochs between re-inferring the offline hidden states."""
    eval_every: int = 1
    eval_episodes: int = 10
    eval_max_steps: int | None = None
    """``None``: the env's time limit."""
    checkpoint_every: int = 1
    """Epochs between checkpoints."""

    _target_: str = "torchrl_maple.configs.builders._make_maple_trainer"

    section = "trainer"

    def check(self) -> None:
        check_schedule(self, self.key)
        for name in TRAINER_INTS:
            positive_int(self.key(name), getattr(self, name))
        positive_int(self.key("eval_max_steps"), self.eval_max_steps, optional=True)
