"""Environments: the ensemble model env for imagined rollouts and its termination rules."""

from torchrl_maple.envs.model_env import EnsembleModelEnv as EnsembleModelEnv
from torchrl_maple.envs.model_env import default_clip_bounds as default_clip_bounds
from torchrl_maple.envs.model_env import imagine as imagine
from torchrl_maple.envs.termination import TERMINATION_RULES as TERMINATION_RULES
from torchrl_maple.envs.termination import get_termination as get_termination
from torchrl_maple.envs.termination import register_termination as register_termination
from torchrl_maple.envs.treasure import TreasureExplorerEnv as TreasureExplorerEnv
