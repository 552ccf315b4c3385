"""bench/policy_horizon.py: the env is put in an offline observation's state, and the per-step
reward and survival over a horizon are those of the real env."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "policy_horizon.py"
spec = importlib.util.spec_from_file_location("policy_horizon", SCRIPT)
policy_horizon = importlib.util.module_from_spec(spec)
spec.loader.exec_module(policy_horizon)


class ConstantPolicy:
    """Acts with ``value`` in every dimension; counts its resets."""

    def __init__(self, action_dim, value=0.0):
        self.action_dim, self.value, self.resets = action_dim, value, 0

    def reset(self):
        self.resets += 1

    def act(self, observation):
        return np.full(self.action_dim, self.value)


@pytest.mark.parametrize("env_id", ["HalfCheetah-v5", "Hopper-v5"])
def test_the_env_takes_the_state_of_an_observation(env_id):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        obs, *_ = env.step(env.action_space.sample())
    other = gym.make(env_id)
    assert np.allclose(policy_horizon.set_state_from_observation(other, obs), obs, atol=1e-8)


def test_a_foreign_observation_is_refused_with_its_shape():
    with pytest.raises(ValueError, match=r"shape \(5,\).*HalfCheetah-v5"):
        policy_horizon.set_state_from_observation(gym.make("HalfCheetah-v5"), np.zeros(5))


def test_reward_per_step_matches_a_hand_rollout():
    env = gym.make("HalfCheetah-v5")
    start, _ = env.reset(seed=1)
    policy = ConstantPolicy(6)
    (out,) = policy_horizon.from_data_states(policy, env, np.stack([start, start]), [7])
    hand = gym.make("HalfCheetah-v5")
    policy_horizon.set_state_from_observation(hand, start)
    rewards = [hand.step(np.zeros(6))[1] for _ in range(7)]
    assert out["reward_per_step"] == pytest.approx(np.mean(rewards))
    assert out["survived_fraction"] == 1.0 and policy.resets == 2


def test_each_horizon_equals_its_own_rollout():
    """One rollout serves every horizon, also where the hopper falls (a constant 0.5 action
    tips it over before 60 steps)."""
    env = gym.make("Hopper-v5")
    starts = np.stack([env.reset(seed=s)[0] for s in range(3)])
    together = policy_horizon.from_data_states(ConstantPolicy(3, 0.5), env, starts, [5, 60])
    apart = [
        policy_horizon.from_data_states(ConstantPolicy(3, 0.5), env, starts, [h])[0]
        for h in (5, 60)
    ]
    assert together == apart
    assert [row["survived_fraction"] for row in together] == [1.0, 0.0]
