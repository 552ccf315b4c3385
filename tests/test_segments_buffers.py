"""Segments cover every valid transition once; buffers sample and stay FIFO."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from torchrl_maple import keys as K
from torchrl_maple.data import make_fifo_buffer, make_segment_buffer, make_segments, segment_steps
from torchrl_maple.data.segments import STEP_INDEX


def _flat(lengths):
    episode = torch.cat([torch.full((n,), i) for i, n in enumerate(lengths)])
    step = torch.cat([torch.arange(n) for n in lengths])
    n = episode.numel()
    return TensorDict(
        {
            K.OBSERVATION: torch.arange(n, dtype=torch.float32).unsqueeze(-1),
            K.EPISODE: episode,
            K.STEP_COUNT: step,
            K.NEXT: {K.REWARD: torch.ones(n, 1)},
        },
        [n],
    )


def test_segments_cover_each_transition_once():
    lengths = [7, 3, 10, 1]
    data = _flat(lengths)
    segments = make_segments(data, 4, {K.POLICY_HIDDEN: (1, 8)})
    # ceil(7/4) + ceil(3/4) + ceil(10/4) + ceil(1/4) = 2 + 1 + 3 + 1
    assert segments.shape == (7,)
    steps = segments["steps"]
    assert steps.shape == (7, 4)
    covered = steps[STEP_INDEX][steps[K.VALID]]
    assert sorted(covered.tolist()) == list(range(sum(lengths)))
    # valid steps carry their own data, padding is zero and invalid
    assert torch.equal(steps[K.OBSERVATION][steps[K.VALID]].squeeze(-1), covered.float())
    assert steps[K.VALID].sum(1).tolist() == [4, 3, 3, 4, 4, 2, 1]
    assert (steps[STEP_INDEX][~steps[K.VALID]] == -1).all()
    assert segments[K.SEGMENT_START].tolist() == [0, 4, 7, 10, 14, 18, 20]
    # a segment never crosses trajectories
    ep = steps[K.EPISODE].masked_fill(~steps[K.VALID], -1)
    assert all(len(set(row[row >= 0].tolist())) == 1 for row in ep)
    assert segments[K.POLICY_HIDDEN].shape == (7, 1, 8)


def test_segment_steps_broadcasts_without_touching_storage():
    segments = make_segments(_flat([5, 5]), 5, {K.POLICY_HIDDEN: (1, 2)})
    segments[K.POLICY_HIDDEN] = torch.arange(4.0).reshape(2, 1, 2)
    steps = segment_steps(segments, [K.POLICY_HIDDEN])
    assert steps[K.POLICY_HIDDEN].shape == (2, 5, 1, 2)
    assert torch.equal(steps[K.POLICY_HIDDEN][1, 3], torch.tensor([[2.0, 3.0]]))
    assert K.POLICY_HIDDEN not in segments["steps"].keys()


def test_segment_buffer_samples_segments():
    segments = make_segments(_flat([9, 6]), 3)
    buffer = make_segment_buffer(segments, batch_size=4)
    batch = buffer.sample()
    assert batch.shape == (4,) and batch["steps"].shape == (4, 3)


def test_fifo_buffer_overwrites_oldest():
    buffer = make_fifo_buffer(capacity=5, batch_size=5)
    for start in (0, 3, 6):
        buffer.extend(TensorDict({"x": torch.arange(start, start + 3)}, [3]))
    assert len(buffer) == 5
    assert sorted(buffer[:]["x"].tolist()) == [4, 5, 6, 7, 8]
