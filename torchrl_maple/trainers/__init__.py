"""Trainers: the MAPLE/MOPO trainer, its hooks and checkpoints (and the world model's training)."""

from torchrl_maple.trainers.checkpoint import load_checkpoint as load_checkpoint
from torchrl_maple.trainers.checkpoint import save_checkpoint as save_checkpoint
from torchrl_maple.trainers.hooks import Checkpointing as Checkpointing
from torchrl_maple.trainers.hooks import Evaluation as Evaluation
from torchrl_maple.trainers.hooks import HiddenStateRefresh as HiddenStateRefresh
from torchrl_maple.trainers.hooks import LogMetrics as LogMetrics
from torchrl_maple.trainers.maple import MapleConfig as MapleConfig
from torchrl_maple.trainers.maple import MapleTrainer as MapleTrainer
from torchrl_maple.trainers.maple import offline_hidden_states as offline_hidden_states
