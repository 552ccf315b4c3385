"""Fixed-length trajectory segments, MAPLE's unit of training (App. B.2: batches of segments).

Each trajectory is cut into consecutive, non-overlapping windows of ``horizon`` steps; the
last window is padded, and ``valid`` marks the real steps. Every transition lands in exactly
one segment. A segment also records its first step's flat index (``segment_start``), the flat
index of every step (``index``, -1 on padding) and slots for the recurrent state at its start.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDict

from torchrl_maple import keys as K

STEP_INDEX = "index"
STEPS = "steps"


def make_segments(
    data: TensorDict,
    horizon: int,
    hidden_shapes: Mapping[str, Sequence[int]] | None = None,
) -> TensorDict:
    """Cut a flat transition TensorDict ``[N]`` into segments ``[S, horizon]``.

    Args:
        data: transitions with contiguous ``episode`` ids and ``step_count`` (``read_d4rl``).
        horizon: segment length H (>= 1).
        hidden_shapes: recurrent-state slots, e.g. ``{"policy_hidden": (1, 128)}``; each becomes
            a zero tensor ``[S, *shape]`` to be filled with the state before the segment's start.

    Returns:
        A TensorDict ``[S]`` holding ``segment_start``, the hidden slots, and ``"steps"``: a
        TensorDict ``[S, H]`` with every key of ``data`` (zeros on padding), ``valid`` and
        ``index`` (flat dataset index, -1 on padding). :func:`segment_steps` gives the steps.
    """
    if not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"segment horizon must be a positive int, got {horizon!r}")
    episode = data[K.EPISODE]
    n = data.shape[0]
    n_episodes = int(episode.max()) + 1
    lengths = torch.bincount(episode, minlength=n_episodes)
    segs_per_episode = (lengths + horizon - 1) // horizon
    first_segment = torch.cumsum(segs_per_episode, 0) - segs_per_episode
    n_segments = int(segs_per_episode.sum())
    # step_count may not start at 0 if leading rows were dropped: use the rank within episode
    episode_start = torch.cumsum(lengths, 0) - lengths
    rank = torch.arange(n) - episode_start[episode]
    seg = first_segment[episode] + rank // horizon  # [N]
    pos = rank % horizon  # [N]

    steps = data.new_zeros(n_segments, horizon)
    steps[seg, pos] = data
    valid = torch.zeros(n_segments, horizon, dtype=torch.bool)
    valid[seg, pos] = True
    steps[K.VALID] = valid
    index = torch.full((n_segments, horizon), -1, dtype=torch.long)
    index[seg, pos] = torch.arange(n)
    steps[STEP_INDEX] = index
    segments = TensorDict({K.SEGMENT_START: index[:, 0], STEPS: steps}, batch_size=[n_segments])
    for key, shape in (hidden_shapes or {}).items():
        segments[key] = torch.zeros(n_segments, *shape)
    return segments


def segment_steps(segments: TensorDict, keys: Sequence[str] = ()) -> TensorDict:
    """The ``[S, H]`` steps of segments ``[S]``, with per-segment ``keys`` broadcast over time.

    A recurrent module in recurrent mode reads its start state at ``[:, 0]``; broadcasting is an
    ``expand`` (no copy), so the stored pool keeps one state per segment.
    """
    steps = segments[STEPS].copy()  # shallow: the stored segments stay untouched
    s, h = steps.shape
    for key in keys:
        value = segments[key]
        steps[key] = value.unsqueeze(1).expand(s, h, *value.shape[1:])
    return steps
