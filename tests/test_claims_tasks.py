"""The CPU-scale claims suite's tasks: InvertedDoublePendulum-v5, Pendulum-v1 and Reacher-v5.

Their termination rules against the real env's ``terminated`` flag, their changed worlds (each
changes a step from the same state and is registered with its exact factor), their reference
returns and snapshots, and their task configs.
"""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
import pytest
import torch

from torchrl_maple.data.scores import normalized_score, reference_scores
from torchrl_maple.envs import get_termination, make_perturbed_env, register_perturbed_env
from torchrl_maple.envs.perturb import CLAIMS_CPU_WORLDS, PERTURB_FIELDS, PerturbationError

TASKS = ("InvertedDoublePendulum-v5", "Pendulum-v1", "Swimmer-v5")
"""The tasks with changed worlds."""
ARMS = ("Reacher-v5", "Pusher-v5")
MEASURED = (*TASKS, *ARMS, "MountainCarContinuous-v0")
"""Every task with shipped snapshots and reference returns (the arms and the mountain car
failed the suite's worlds gate, so they have no changed worlds)."""
NO_TERMINAL = ("Pendulum-v1", "Reacher-v5", "Pusher-v5", "Swimmer-v5")
QUALITIES = ("medium", "medium-replay")


def _random_rollouts(env_id: str, episodes: int, max_steps: int = 200):
    """``(obs, act, next_obs, terminated)`` of uniform-random episodes (seeded)."""
    env = gym.make(env_id, max_episode_steps=max_steps)
    env.action_space.seed(0)
    obs, act, nxt, term = [], [], [], []
    for episode in range(episodes):
        o, _ = env.reset(seed=episode)
        done = False
        while not done:
            a = env.action_space.sample()
            n, _, terminated, truncated, _ = env.step(a)
            obs.append(o), act.append(a), nxt.append(n), term.append(terminated)
            o, done = n, terminated or truncated
    env.close()
    as_tensor = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    return as_tensor(obs), as_tensor(act), as_tensor(nxt), np.asarray(term)


@pytest.mark.parametrize("env_id", (*TASKS, *ARMS))
def test_termination_rule_matches_the_env(env_id):
    obs, act, nxt, terminated = _random_rollouts(env_id, episodes=40, max_steps=60)
    predicted = get_termination(env_id)(obs, act, nxt)
    assert predicted.shape == (len(terminated), 1) and predicted.dtype == torch.bool
    np.testing.assert_array_equal(predicted.squeeze(-1).numpy(), terminated)
    if env_id in NO_TERMINAL:
        assert not terminated.any()  # no terminal state: the rule must never fire on real data
    else:
        assert terminated.sum() == 40  # every random episode falls within 60 steps


def test_double_pendulum_rule_is_the_tip_height():
    """Hand computation: upright (tip at 1.2) is alive; t1 = t2 = 0.6 puts the tip at
    0.6 cos 0.6 + 0.6 cos 1.2 = 0.713 <= 1 (done); a NaN or |s'| >= 100 state is done."""
    rule = get_termination("inverteddoublependulum")
    upright = [0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    bent = [0.0, np.sin(0.6), np.sin(0.6), np.cos(0.6), np.cos(0.6), 0.0, 0.0, 0.0, 0.0]
    nan = [float("nan")] + upright[1:]
    far = upright[:5] + [150.0] + upright[6:]
    nxt = torch.tensor([upright, bent, nan, far], dtype=torch.float32)
    done = rule(nxt, torch.zeros(4, 1), nxt).squeeze(-1).tolist()
    assert done == [False, True, True, True]


def test_reacher_rule_lets_a_fast_arm_live():
    """Hand computation: a motor held at full control spins Reacher's arm to ~126 rad/s within
    an episode, a real state that a ``|s'| < 100`` bound would end; 1000 or NaN is done."""
    rule = get_termination("reacher")
    state = [1.0, 1.0, 0.0, 0.0, 0.1, -0.1, 0.0, 0.0, 0.05, 0.05]
    fast, far, nan = list(state), list(state), list(state)
    fast[6], far[6], nan[7] = 126.0, 1000.0, float("nan")
    nxt = torch.tensor([state, fast, far, nan], dtype=torch.float32)
    assert rule(nxt, torch.zeros(4, 2), nxt).squeeze(-1).tolist() == [False, False, True, True]


def test_mountain_car_rule_is_the_goal():
    """By hand: at x = 0.46 moving right the car is at the goal; moving left, or short of 0.45,
    it is not; a NaN state is done. Checked against the env from a state set next to the goal."""
    rule = get_termination("MountainCarContinuous-v0")
    nxt = torch.tensor([[0.46, 0.01], [0.46, -0.01], [0.3, 0.05], [float("nan"), 0.0]])
    assert rule(nxt, torch.zeros(4, 1), nxt).squeeze(-1).tolist() == [True, False, False, True]
    env = gym.make("MountainCarContinuous-v0")
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.44, 0.02])
    obs, _, terminated, _, _ = env.step(np.array([1.0], dtype=np.float32))
    assert (
        terminated
        and rule(
            *(torch.tensor(x[None], dtype=torch.float32) for x in (obs, np.ones(1), obs))
        ).item()
    )
    env.close()


def _state(env) -> tuple:
    base = env.unwrapped
    if hasattr(base, "data"):
        return base.data.qpos.copy(), base.data.qvel.copy()
    return (base.state.copy(),)


def _set_state(env, state) -> None:
    base = env.unwrapped
    if hasattr(base, "data"):
        base.set_state(*state)
    else:
        base.state = state[0].copy()


def _step_from(env_id: str, spec, state, action) -> np.ndarray:
    env = make_perturbed_env(env_id, spec)
    env.reset(seed=0)
    _set_state(env, state)
    obs = env.step(action)[0]
    env.close()
    return obs


@pytest.mark.parametrize("env_id", TASKS)
def test_each_changed_world_changes_a_step(env_id):
    env = gym.make(env_id)
    env.reset(seed=3)
    for _ in range(3):
        env.step(env.action_space.sample())
    state = _state(env)
    action = np.full(env.action_space.shape, 0.5 * env.action_space.high, dtype=np.float32)
    env.close()
    original = _step_from(env_id, None, state, action)
    assert np.array_equal(original, _step_from(env_id, None, state, action))  # deterministic
    worlds = CLAIMS_CPU_WORLDS[env_id]
    assert set(worlds) == {"harder", "easier"}
    steps = {name: _step_from(env_id, spec, state, action) for name, spec in worlds.items()}
    for name, obs in steps.items():
        assert not np.allclose(obs, original, atol=1e-6), f"{env_id} {name} changes nothing"
    assert not np.allclose(steps["harder"], steps["easier"], atol=1e-6)


@pytest.mark.parametrize("env_id", TASKS)
def test_changed_worlds_are_registered_with_their_exact_factor(env_id):
    for spec in CLAIMS_CPU_WORLDS[env_id].values():
        field, factor = spec.split(":")
        gym_id = register_perturbed_env(env_id, spec)
        name, version = env_id.rsplit("-", 1)
        assert gym_id == f"torchrl_maple/{name}-{field}{factor}-{version}"
        assert gym.spec(gym_id).kwargs["perturb"] == {field: float(factor)}
        assert gym.spec(gym_id).max_episode_steps == gym.spec(env_id).max_episode_steps
        env, base = gym.make(gym_id), gym.make(env_id)
        if hasattr(base.unwrapped, "model"):
            path = PERTURB_FIELDS[field][0].split(".")
            got, want = (functools.reduce(getattr, path, e.unwrapped.model) for e in (env, base))
            i = np.abs(np.asarray(want)).argmax()  # a field's non-zero entry (gravity's z)
            got, want = np.asarray(got).ravel()[i], np.asarray(want).ravel()[i]
        else:
            attr = {"gravity": "g", "mass": "m"}[field]
            got, want = getattr(env.unwrapped, attr), getattr(base.unwrapped, attr)
        assert got == pytest.approx(want * float(factor), rel=1e-12)
        env.close(), base.close()


def test_pendulum_refuses_a_field_it_does_not_have():
    with pytest.raises(PerturbationError, match="'friction'.*Pendulum-v1"):
        make_perturbed_env("Pendulum-v1", "friction:0.5")


@pytest.mark.parametrize("env_id", MEASURED)
def test_reference_returns_normalize_random_to_0_and_expert_to_100(env_id):
    random_return, expert_return = reference_scores(env_id)
    assert expert_return > random_return
    assert normalized_score(random_return, env_id) == pytest.approx(0.0)
    assert normalized_score(expert_return, env_id) == pytest.approx(100.0)


@pytest.mark.parametrize("env_id", MEASURED)
def test_snapshots_are_shipped_and_medium_is_the_first_past_half_way(env_id):
    """The medium target is half-way between the random and the best return (normalized 50);
    ``medium`` is the first snapshot whose evaluation reached it, the replay ones come before."""
    from torchrl_maple.behavior.manifest import MEDIUM_TARGETS, check_manifest, load_manifest

    assert not [p for p in check_manifest() if p.startswith(env_id)]
    entry = load_manifest()[env_id]
    snaps = entry["snapshots"]
    assert {"random", "medium", "expert", "replay_1", "replay_4"} <= set(snaps)
    target = MEDIUM_TARGETS[env_id]
    assert entry["medium_target"] == target and entry["medium_target_reached"]
    low, best = reference_scores(env_id)[0], snaps["expert"]["return_mean"]
    assert target == pytest.approx((low + best) / 2, abs=0.05 * (best - low))
    assert snaps["medium"]["return_mean"] >= target > snaps["replay_4"]["return_mean"]
    assert snaps["random"]["step"] == 0 < snaps["medium"]["step"] <= snaps["expert"]["step"]
    assert all(snap["bytes"] < 1_000_000 for snap in snaps.values())


@pytest.mark.parametrize("env_id", TASKS)
@pytest.mark.parametrize("quality", QUALITIES)
@pytest.mark.parametrize("recipe", ["maple", "offline"])
def test_task_configs_compose(env_id, quality, recipe):
    from hydra import compose, initialize_config_dir

    from torchrl_maple.cli.tasks import CONFIG_DIR
    from torchrl_maple.data.quality import task_name

    task = task_name(env_id, quality)
    algo = "maple" if recipe == "maple" else "bc"
    with initialize_config_dir(str(CONFIG_DIR), version_base=None):
        cfg = compose(config_name=recipe, overrides=[f"task={task}", f"algo={algo}"])
    assert cfg.task.name == task and cfg.task.env_id == env_id and cfg.task.quality == quality
    if recipe == "maple":
        assert cfg.algo.horizon == 10 and cfg.algo.penalty_coef == 0.25  # the paper's defaults
    get_termination(cfg.task.env_id)  # the task's model rollouts have a rule
