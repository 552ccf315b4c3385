"""Environments: the ensemble model env for imagined rollouts and its termination rules."""

from torchrl_maple.envs.model_env import EnsembleModelEnv, default_clip_bounds, imagine
from torchrl_maple.envs.termination import (
    TERMINATION_RULES,
    get_termination,
    register_termination,
)
