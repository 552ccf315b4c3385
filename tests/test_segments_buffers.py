"""Segments cover every valid transition once; the offline buffer samples whole segments
uniformly; the model pool keeps the last rollout rounds."""

from __future__ import annotations

import pytest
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


def test_offline_segment_buffer_samples_whole_stored_segments_uniformly():
    segments = make_segments(_flat([9, 6, 2]), 3)  # 3 + 2 + 1 = 6 segments
    buffer = make_segment_buffer(segments, batch_size=4)
    assert len(buffer) == segments.shape[0] == 6
    torch.manual_seed(0)
    batch = buffer.sample()
    assert batch.shape == (4,) and batch["steps"].shape == (4, 3)
    # each sampled row is one stored segment, steps, valid mask and start included
    index = batch["index"]
    for key in (K.SEGMENT_START, ("steps", K.OBSERVATION), ("steps", K.VALID)):
        assert torch.equal(batch[key], segments[index][key])
    # uniform over segments: 6,000 draws, each segment within 5 sigma of 1,000
    draws = torch.cat([buffer.sample(600)["index"] for _ in range(10)])
    counts = torch.bincount(draws, minlength=6).float()
    assert (counts - 1000).abs().max() < 5 * (6000 * (1 / 6) * (5 / 6)) ** 0.5
    torch.manual_seed(0)
    assert torch.equal(buffer.sample()["index"], index)  # seeded


def test_segment_buffer_needs_segments_or_a_capacity():
    with pytest.raises(ValueError, match="segments or a capacity"):
        make_segment_buffer(None, batch_size=4)
    pool = make_segment_buffer(None, batch_size=4, capacity=10)
    assert len(pool) == 0


def test_model_pool_keeps_the_last_rounds():
    """MAPLE's pool of 5 rollout rounds: a pool of k rounds' segments holds the last k rounds,
    and batches draw from those only, uniformly."""
    round_size, k = 50, 2
    pool = make_fifo_buffer(capacity=k * round_size, batch_size=400)
    for r in range(5):
        pool.extend(TensorDict({"round": torch.full((round_size,), r)}, [round_size]))
        assert len(pool) == min(r + 1, k) * round_size
    assert sorted(pool[:]["round"].unique().tolist()) == [3, 4]
    rounds = pool.sample()["round"]
    assert set(rounds.tolist()) == {3, 4} and abs((rounds == 4).float().mean() - 0.5) < 0.1
    with pytest.raises(ValueError, match="capacity and batch_size"):
        make_fifo_buffer(capacity=0, batch_size=1)
