"""bench/policy_horizon.py: the env is put in an offline observation's state, and the per-step
reward and survival over a horizon are those of the real env."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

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


class StandStillModel:
    """An ensemble of 3 (2 elites) that predicts no change, a reward of 1 + member index and a
    unit standard deviation in every output."""

    elites = [0, 2]

    def __call__(self, obs, action):
        n, d = obs.shape
        mean = torch.zeros(3, n, 1 + d)
        mean[..., 0] = torch.arange(3.0)[:, None] + 1
        return mean, torch.zeros(3, n, 1 + d)


def test_the_reset_trace_holds_the_real_and_predicted_steps():
    env = gym.make("HalfCheetah-v5")
    out = policy_horizon.model_gap_from_reset(
        ConstantPolicy(6, 0.3), env, StandStillModel(), trace_steps=(0, 7, 5000)
    )
    hand = gym.make("HalfCheetah-v5")
    obs, _ = hand.reset(seed=0)
    steps = []
    for _ in range(8):
        nxt, reward, *_ = hand.step(np.full(6, 0.3))
        steps.append((reward, np.mean((nxt - obs) ** 2)))
        obs = nxt
    assert [row["step"] for row in out["trace"]] == [0, 7]  # 5000 is past the episode's end
    for row, (reward, mse) in zip(out["trace"], [steps[0], steps[7]]):
        assert row["real_reward"] == pytest.approx(reward, rel=1e-5)
        assert row["next_obs_mse"] == pytest.approx(mse, rel=1e-4)
        assert row["model_reward"] == pytest.approx(2.0)  # the elites' mean of 1 and 3
        assert row["penalty"] == pytest.approx(np.sqrt(18))  # |unit std| over 1 + 17 outputs
    assert out["steps"] == 1000 and out["penalty_max"] == pytest.approx(np.sqrt(18))


def test_the_model_rollout_from_data_states_follows_the_elites_mean():
    """The stand-in predicts no change and a reward of 2 (its elites' mean): every horizon earns
    2 per step with a penalty of |unit std| = sqrt(18); a rule that ends every step ends each
    rollout after its first step."""
    env = gym.make("HalfCheetah-v5")
    starts = np.stack([env.reset(seed=s)[0] for s in range(2)])
    never = policy_horizon.get_termination("none")
    rows = policy_horizon.model_from_data_states(
        ConstantPolicy(6), StandStillModel(), never, starts, [3, 8]
    )
    for row in rows:
        assert row["reward_per_step"] == pytest.approx(2.0)
        assert row["penalty_per_step"] == pytest.approx(np.sqrt(18))
        assert row["survived_fraction"] == 1.0

    def always(obs, act, next_obs):
        return torch.ones(next_obs.shape[0], 1, dtype=torch.bool)

    ended = policy_horizon.model_from_data_states(
        ConstantPolicy(6), StandStillModel(), always, starts, [3]
    )
    assert ended[0]["survived_fraction"] == 0.0 and ended[0]["reward_per_step"] == 2.0


def test_the_one_step_gap_matches_a_hand_step():
    """One real step per start with the policy's and with the data's action, against the
    stand-in's reward of 2 and penalty sqrt(18): the gap, its coverage by lambda * U and the
    next-state error are those of a hand step."""
    env = gym.make("HalfCheetah-v5")
    starts = np.stack([env.reset(seed=s)[0] for s in range(3)])
    data_actions = np.full((3, 6), -0.4)
    out = policy_horizon.one_step_gap(
        ConstantPolicy(6, 0.2), env, StandStillModel(), starts, data_actions, penalty_coef=0.1
    )
    hand = gym.make("HalfCheetah-v5")
    for name, action in (("policy_action", 0.2), ("data_action", -0.4)):
        real, mse = [], []
        for start in starts:
            obs = policy_horizon.set_state_from_observation(hand, start)
            nxt, reward, *_ = hand.step(np.full(6, action))
            real.append(reward)
            mse.append(np.mean((nxt - obs) ** 2))
        row = out[name]
        assert row["real_reward"] == pytest.approx(np.mean(real), rel=1e-5)
        assert row["model_minus_real"] == pytest.approx(2.0 - np.mean(real), rel=1e-4)
        covered = np.mean(0.1 * np.sqrt(18) >= np.abs(2.0 - np.array(real)))
        assert row["penalty_covers_error_fraction"] == pytest.approx(covered)
        assert row["penalized_model_reward"] == pytest.approx(2.0 - 0.1 * np.sqrt(18), rel=1e-5)
        assert row["next_obs_mse"] == pytest.approx(np.mean(mse), rel=1e-4)
    assert out["starts"] == 3 and out["penalty_coef"] == 0.1
    # |2 - r| is about 2 here: 0.1 * sqrt(18) does not cover it, 1.0 * sqrt(18) does
    assert out["policy_action"]["penalty_covers_error_fraction"] == 0.0
    wide = policy_horizon.one_step_gap(
        ConstantPolicy(6, 0.2), env, StandStillModel(), starts, data_actions, penalty_coef=1.0
    )
    assert wide["policy_action"]["penalty_covers_error_fraction"] == 1.0


def test_the_world_model_is_the_given_then_the_configured_then_the_runs_own(tmp_path):
    pick = policy_horizon.run_world_model
    assert pick(tmp_path) is None  # a run without one: the model's sections are left out
    (tmp_path / "world_model.pt").write_bytes(b"x")  # trained and written by the run itself
    assert pick(tmp_path) == str(tmp_path / "world_model.pt")
    assert pick(tmp_path, configured="/m/configured.pt") == "/m/configured.pt"
    assert pick(tmp_path, "/m/given.pt", "/m/configured.pt") == "/m/given.pt"
