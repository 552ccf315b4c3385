"""Tensordict keys used across torchrl_maple, declared once.

TorchRL's standard names are reused where they exist (``observation``, ``action``,
``("next", "reward")``, ``is_init``); the keys MAPLE adds are declared here.
"""

from __future__ import annotations

OBSERVATION = "observation"
ACTION = "action"
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"
NEXT = "next"
IS_INIT = "is_init"

PREV_ACTION = "prev_action"
"""The action taken before this step (zeros at a trajectory start); input of the context GRU."""
EPISODE = "episode"
"""Trajectory id of a transition (TorchRL's ``SliceSampler`` default ``traj_key``)."""
STEP_COUNT = "step_count"
"""Index of a transition within its trajectory."""
VALID = "valid"
"""Mask of real (non-padded, not past termination) steps in a segment."""
SEGMENT_START = "segment_start"
"""Flat dataset index of a segment's first step."""
CONTEXT = "context"
MODEL_INDEX = "model_index"
PENALTY = "penalty"
RAW_REWARD = "raw_reward"
POLICY_HIDDEN = "policy_hidden"
VALUE_HIDDEN = "value_hidden"

NEXT_OBSERVATION = (NEXT, OBSERVATION)
NEXT_REWARD = (NEXT, REWARD)
NEXT_DONE = (NEXT, DONE)
NEXT_TERMINATED = (NEXT, TERMINATED)
NEXT_TRUNCATED = (NEXT, TRUNCATED)
