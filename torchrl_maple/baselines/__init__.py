"""Model-free offline baselines built from TorchRL's losses: IQL, CQL, TD3+BC and BC."""

from torchrl_maple.baselines.budget import maple_schedule, resolve_budget
from torchrl_maple.baselines.losses import BASELINES, DEFAULTS, Baseline, OptimGroup, make_baseline
from torchrl_maple.baselines.networks import (
    ObservationNormalizer,
    make_deterministic_actor,
    make_qvalue,
    make_stochastic_actor,
    make_value,
)
from torchrl_maple.baselines.summary import benchmark_summary, dataset_task
from torchrl_maple.baselines.trainer import BaselineTrainer, GroupedLoss, OfflineConfig

__all__ = [
    "BASELINES",
    "DEFAULTS",
    "Baseline",
    "BaselineTrainer",
    "GroupedLoss",
    "ObservationNormalizer",
    "OfflineConfig",
    "OptimGroup",
    "benchmark_summary",
    "dataset_task",
    "maple_schedule",
    "make_baseline",
    "make_deterministic_actor",
    "make_qvalue",
    "make_stochastic_actor",
    "make_value",
    "resolve_budget",
]
