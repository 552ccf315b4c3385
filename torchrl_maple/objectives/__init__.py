"""Losses: sequence SAC around TorchRL's SACLoss (MAPLE, MOPO) and its factory."""

from torchrl_maple.objectives.factory import make_maple_loss as make_maple_loss
from torchrl_maple.objectives.sequence_sac import SequenceSACLoss as SequenceSACLoss
from torchrl_maple.objectives.sequence_sac import sequence_contexts as sequence_contexts
from torchrl_maple.objectives.target_bounds import (
    penalized_reward_bounds as penalized_reward_bounds,
)
from torchrl_maple.objectives.target_bounds import q_target_bounds as q_target_bounds
