"""Normalized scores against a hand computation; a generated HalfCheetah-v5 dataset reads back."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torchrl_maple import keys as K
from torchrl_maple.data import env_family, normalized_score, read_d4rl, reference_scores


def test_normalized_score_matches_hand_computation():
    # D4RL halfcheetah: random -280.178953, expert 12135.0
    expected = 100 * (5000 + 280.178953) / (12135.0 + 280.178953)
    for name in ("HalfCheetah-v5", "halfcheetah-medium-v2", "halfcheetah-medium-v5"):
        assert normalized_score(5000.0, name) == pytest.approx(expected)
    assert normalized_score(-20.272305, "Hopper-v5") == pytest.approx(0.0)
    assert normalized_score(4592.3, "walker2d-expert-v2") == pytest.approx(100.0)
    scores = normalized_score(torch.tensor([1.629008, 4592.3]), "Walker2d-v5")
    assert torch.allclose(scores, torch.tensor([0.0, 100.0]))


def test_unknown_env_family_is_a_clear_error():
    assert env_family("half_cheetah-random") == "halfcheetah"
    with pytest.raises(KeyError, match="no D4RL reference scores for env 'HumanoidStandup-v5'"):
        reference_scores("HumanoidStandup-v5")


def test_generated_halfcheetah_reads_back(halfcheetah_5k):
    path, generated = halfcheetah_5k
    ds = read_d4rl(path, env_id="HalfCheetah-v5")
    td = ds.data
    assert td.shape == (5000,)
    assert td[K.OBSERVATION].shape == (5000, 17) and td[K.ACTION].shape == (5000, 6)
    assert (td == generated.data).all()
    assert ds.metadata["env_id"] == "HalfCheetah-v5" and ds.metadata["seed"] == 0
    assert "torch" in ds.metadata["versions"]
    stats = ds.stats
    # HalfCheetah never terminates and truncates at 1000 steps: 5 trajectories of 1000
    assert stats.n_trajectories == 5 and not td[K.NEXT_TERMINATED].any()
    assert td[K.NEXT_TRUNCATED].sum() == 5
    obs = td[K.OBSERVATION].numpy().astype(np.float64)
    np.testing.assert_allclose(stats.obs_mean.numpy(), obs.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(stats.obs_std.numpy(), obs.std(0), rtol=1e-4, atol=1e-5)
    rewards = td[K.NEXT_REWARD].reshape(5, 1000).double().sum(1)
    assert stats.return_mean == pytest.approx(rewards.mean().item(), rel=1e-5)
    assert stats.return_min == pytest.approx(rewards.min().item(), rel=1e-5)
    assert (stats.obs_min <= td[K.NEXT_OBSERVATION].min(0).values).all()
    assert (td[K.ACTION].abs() <= 1).all()
    assert ds.metadata["behavior_return_mean"] == pytest.approx(stats.return_mean, rel=1e-4)


def test_collect_is_seeded():
    from torchrl_maple.data import collect_dataset

    a = collect_dataset("Pendulum-v1", 300, seed=7, progress=False)
    b = collect_dataset("Pendulum-v1", 300, seed=7, progress=False)
    c = collect_dataset("Pendulum-v1", 300, seed=8, progress=False)
    assert (a.data == b.data).all()
    assert not torch.equal(a.data[K.ACTION], c.data[K.ACTION])
    # Pendulum's time limit is 200 steps; the data end is marked truncated too
    assert a.data[K.NEXT_TRUNCATED].reshape(-1).nonzero().reshape(-1).tolist() == [199, 299]
