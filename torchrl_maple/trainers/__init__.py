"""Trainers on TorchRL's ``Trainer``: the offline base, MAPLE/MOPO, their hooks and checkpoints
(the world model's training is in :mod:`torchrl_maple.world_model`)."""

from torchrl_maple.checkpoint import latest_checkpoint as latest_checkpoint
from torchrl_maple.trainers.base import EpochClock as EpochClock
from torchrl_maple.trainers.base import OfflineTrainer as OfflineTrainer
from torchrl_maple.trainers.checkpoint import load_trainer as load_trainer
from torchrl_maple.trainers.checkpoint import save_trainer as save_trainer
from torchrl_maple.trainers.hooks import Checkpointing as Checkpointing
from torchrl_maple.trainers.hooks import Evaluation as Evaluation
from torchrl_maple.trainers.hooks import HiddenStateRefresh as HiddenStateRefresh
from torchrl_maple.trainers.hooks import LogMetrics as LogMetrics
from torchrl_maple.trainers.maple import MapleConfig as MapleConfig
from torchrl_maple.trainers.maple import MapleTrainer as MapleTrainer
from torchrl_maple.trainers.maple import offline_hidden_states as offline_hidden_states
