"""Losses: sequence SAC around TorchRL's SACLoss (MAPLE, MOPO)."""

from torchrl_maple.objectives.sequence_sac import SequenceSACLoss as SequenceSACLoss
from torchrl_maple.objectives.sequence_sac import sequence_contexts as sequence_contexts
