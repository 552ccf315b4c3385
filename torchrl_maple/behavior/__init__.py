"""Behaviour policies for the benchmark datasets: SAC trained online, shipped as small snapshots."""

from torchrl_maple.behavior.agent import (
    make_actor,
    make_actor_net,
    make_qvalue,
    make_sac,
    sac_update,
)
from torchrl_maple.behavior.policy import SnapshotPolicy, save_snapshot, squashed_action
from torchrl_maple.behavior.train import SACConfig, SACTrainer

__all__ = [
    "SACConfig",
    "SACTrainer",
    "SnapshotPolicy",
    "make_actor",
    "make_actor_net",
    "make_qvalue",
    "make_sac",
    "sac_update",
    "save_snapshot",
    "squashed_action",
]
