"""Treasure Explorer (paper Sec. 5): env, exact references, GRU/PPO plumbing, learning, recipe."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_maple import keys as K
from torchrl_maple.envs.treasure import OBJECTS, RIGHT, UP, WORLD, WORLDS, TreasureExplorerEnv
from torchrl_maple.envs.treasure_policies import (
    action_sequence,
    bayes_optimal_return,
    reference_returns,
    tabular_policy,
)
from torchrl_maple.trainers.treasure_ppo import (
    PPOConfig,
    collect,
    evaluate,
    make_adaptable_agent,
    make_conservative_agent,
    make_ppo_loss,
    train_ppo,
)

ROOT = Path(__file__).resolve().parents[1]


def _always(action: int):
    def policy(td):
        n = td.batch_size[0]
        return td.set(K.ACTION, torch.nn.functional.one_hot(torch.full((n,), action), 2))

    return policy


# --- environment -------------------------------------------------------------------------------


def test_env_specs():
    check_env_specs(TreasureExplorerEnv(7, seed=3))


@pytest.mark.parametrize(
    "world, up_reward", [("ghost", -10.0), ("nothing", 0.0), ("treasure", 10.0)]
)
def test_env_rewards_observations_done(world, up_reward):
    env = TreasureExplorerEnv(3, world=world)
    up = env.rollout(10, _always(UP))  # stops at the horizon
    right = env.rollout(10, _always(RIGHT))
    assert up.batch_size == (3, 5) and right.batch_size == (3, 5)
    assert (up[K.NEXT_REWARD] == up_reward).all() and (right[K.NEXT_REWARD] == 1.0).all()
    # the observation shows the object just hit (start before any hit) and the time used
    shown = up[K.NEXT_OBSERVATION][..., : len(OBJECTS)].argmax(-1)
    assert (shown == OBJECTS.index(world)).all()
    assert (right[K.NEXT_OBSERVATION][..., : len(OBJECTS)].argmax(-1) == 1).all()
    assert (up[K.OBSERVATION][:, 0, 0] == 1).all()  # "start"
    assert torch.allclose(up[K.NEXT_OBSERVATION][0, :, -1], torch.arange(1, 6) / 5)
    assert (up[K.PREV_ACTION][:, 0] == 0).all() and (up[K.NEXT, K.PREV_ACTION][..., UP] == 1).all()
    done = up[K.NEXT_DONE].squeeze(-1)
    assert not done[:, :-1].any() and done[:, -1].all()
    assert (up[K.NEXT_TERMINATED] == up[K.NEXT_DONE]).all() and not up[K.NEXT_TRUNCATED].any()


def test_world_draws_seeded_uniform_and_weighted():
    worlds = TreasureExplorerEnv(6000, seed=1).reset()[WORLD]
    freq = torch.bincount(worlds, minlength=3).float() / 6000
    assert torch.allclose(freq, torch.full((3,), 1 / 3), atol=0.03)
    assert torch.equal(worlds, TreasureExplorerEnv(6000, seed=1).reset()[WORLD])
    assert not torch.equal(worlds, TreasureExplorerEnv(6000, seed=2).reset()[WORLD])
    only = TreasureExplorerEnv(50, world_probs=[0, 0, 2]).reset()[WORLD]
    assert (only == WORLDS.index("treasure")).all()


def test_partial_reset_keeps_other_rows():
    env = TreasureExplorerEnv(2, seed=0)
    td = env.reset()
    td = env.step_and_maybe_reset(_always(UP)(td))[1]
    assert (td[K.STEP_COUNT] == 1).all()
    td.set("_reset", torch.tensor([[True], [False]]))
    out = env.reset(td)
    assert out[K.STEP_COUNT].squeeze(-1).tolist() == [0, 1]
    assert out[K.OBSERVATION][0, 0] == 1 and out[K.OBSERVATION][1, 0] == 0


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: TreasureExplorerEnv(2, world="dragon"), "unknown world 'dragon'"),
        (lambda: TreasureExplorerEnv(2, world_probs=[1, 1]), "world_probs must be 3"),
        (lambda: TreasureExplorerEnv(2, world_probs=[1, -1, 1]), "world_probs must be 3"),
        (lambda: TreasureExplorerEnv(0), "num_envs must be >= 1"),
        (lambda: TreasureExplorerEnv(2, horizon=0), "horizon must be >= 1"),
        (lambda: action_sequence("greedy", "ghost"), "unknown reference policy 'greedy'"),
        (lambda: tabular_policy("greedy"), "unknown reference policy 'greedy'"),
        (lambda: PPOConfig(num_envs=4, minibatches=8), "minibatches"),
        (lambda: PPOConfig(iterations=0), "iterations must be >= 1"),
        (lambda: reference_returns(world_probs=[1, 2]), "world_probs must be 3"),
    ],
)
def test_bad_input_raises_clear_error(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# --- exact references ----------------------------------------------------------------------------


def test_reference_returns_equal_hand_computation():
    refs = reference_returns()  # ghost -10, horizon 5
    hand = {
        "ghost": {"optimal": 5, "probe_reduce": -10 + 4 * 1, "conservative": 5},
        "nothing": {"optimal": 5, "probe_reduce": 0 + 4 * 1, "conservative": 5},
        "treasure": {"optimal": 5 * 10, "probe_reduce": 5 * 10, "conservative": 5},
    }
    assert refs["worlds"] == hand
    assert refs["average"] == {"optimal": 20.0, "probe_reduce": 16.0, "conservative": 5.0}
    # the paper's other ghost value
    light = reference_returns(ghost_reward=-1.0)
    assert light["worlds"]["ghost"]["probe_reduce"] == -1 + 4
    assert light["average"] == {"optimal": 20.0, "probe_reduce": 19.0, "conservative": 5.0}
    assert reference_returns(world_probs=[0, 0, 1])["average"]["probe_reduce"] == 50.0
    assert action_sequence("probe_reduce", "nothing") == [UP, RIGHT, RIGHT, RIGHT, RIGHT]


@pytest.mark.parametrize("ghost", [-10.0, -1.0])
def test_probe_reduce_is_the_best_adaptive_behaviour(ghost):
    best = bayes_optimal_return(ghost_reward=ghost)
    assert best == pytest.approx(reference_returns(ghost_reward=ghost)["average"]["probe_reduce"])
    assert best < reference_returns(ghost_reward=ghost)["average"]["optimal"]
    # with the treasure nearly impossible, not probing (5) beats probing: the DP is not a tautology
    rare = bayes_optimal_return(ghost_reward=ghost, world_probs=[1, 1, 0.01])
    assert rare == pytest.approx(5.0)
    assert (
        reference_returns(ghost_reward=ghost, world_probs=[1, 1, 0.01])["average"]["probe_reduce"]
        < 5.0
    )


def test_tabular_policies_in_env_match_exact_returns():
    refs = reference_returns()["worlds"]
    for kind in ("optimal", "probe_reduce", "conservative"):
        res = evaluate(tabular_policy(kind), lambda w: TreasureExplorerEnv(4, world=w))
        for world in WORLDS:
            assert res[world]["return"] == refs[world][kind], (kind, world)
            assert res[world]["up"] == [float(a) for a in action_sequence(kind, world)]


# --- GRU / PPO plumbing ----------------------------------------------------------------------


def test_recurrent_contexts_equal_rollout_and_gradients_reach_the_gru():
    torch.manual_seed(0)
    agent = make_adaptable_agent(hidden_size=16, context_dim=4, num_cells=(16,))
    env = agent.wrap_env(TreasureExplorerEnv(6, seed=0))
    td = collect(agent, env, 5)
    stepped = td[K.CONTEXT].clone()
    agent.annotate(td)  # recurrent mode over [B, T] from the stored hidden state
    assert torch.allclose(td[K.CONTEXT], stepped, atol=1e-5)
    assert torch.allclose(td[K.NEXT, K.CONTEXT][:, :-1], stepped[:, 1:], atol=1e-5)
    loss, gae = make_ppo_loss(agent, PPOConfig(num_envs=6, minibatches=1))
    with torch.no_grad():
        gae(agent.annotate(td))
    out = loss(agent.annotate(td.clone()))
    out["loss_objective"].backward()
    policy_phi, value_phi = agent.extractors
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in policy_phi.parameters())
    assert all(p.grad is None for p in value_phi.parameters())
    agent.zero_grad(set_to_none=True)
    loss(agent.annotate(td.clone()))["loss_critic"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in value_phi.parameters())


def _behaviour(results):
    return {w: results[w]["up"] for w in WORLDS}


def test_adaptable_policy_learns_probe_reduce():
    torch.manual_seed(0)
    agent = make_adaptable_agent(hidden_size=32, context_dim=8, num_cells=(32, 32))
    cfg = PPOConfig(num_envs=256, iterations=30, minibatches=2)
    history = train_ppo(agent, TreasureExplorerEnv(cfg.num_envs, seed=0), cfg)
    assert history[-1]["return"] > history[0]["return"] + 5
    res = evaluate(agent.policy(), lambda w: agent.wrap_env(TreasureExplorerEnv(8, world=w)))
    average = sum(res[w]["return"] for w in WORLDS) / 3
    assert average >= 0.95 * reference_returns()["average"]["probe_reduce"]
    # probe first (up), then the optimal policy of the world seen
    assert _behaviour(res) == {
        "ghost": [1.0, 0.0, 0.0, 0.0, 0.0],
        "nothing": [1.0, 0.0, 0.0, 0.0, 0.0],
        "treasure": [1.0, 1.0, 1.0, 1.0, 1.0],
    }


def test_conservative_policy_always_goes_right():
    torch.manual_seed(0)
    agent = make_conservative_agent(num_cells=(32, 32))
    cfg = PPOConfig(num_envs=128, iterations=12, unknown_penalty=100.0)
    train_ppo(agent, TreasureExplorerEnv(cfg.num_envs, seed=0), cfg)
    res = evaluate(agent.policy(), lambda w: TreasureExplorerEnv(8, world=w))
    assert _behaviour(res) == {w: [0.0] * 5 for w in WORLDS}
    assert all(res[w]["return"] == 5.0 for w in WORLDS)


def test_state_is_in_the_tensordict():
    """The env is stateless: a step reads the world and the step count from the tensordict,
    so another instance (another fixed world) continues the same episodes."""
    td = TreasureExplorerEnv(2, world="treasure").reset()
    assert td[WORLD].tolist() == [2, 2] and td[K.STEP_COUNT].tolist() == [[0], [0]]
    td[WORLD] = torch.tensor([0, 2])  # ghost, treasure
    td[K.STEP_COUNT] = torch.tensor([[0], [4]])  # the second episode is at its last decision
    td[K.ACTION] = torch.tensor([[0.0, 1.0], [0.0, 1.0]])  # up, up
    out = TreasureExplorerEnv(2, world="nothing").step(td)["next"]
    assert out[K.REWARD].squeeze(-1).tolist() == [-10.0, 10.0]  # the tensordict's worlds
    assert out[K.DONE].squeeze(-1).tolist() == [False, True]  # its step counts
    assert out[WORLD].tolist() == [0, 2]


# --- recipe smoke ------------------------------------------------------------------------------


def test_recipe_smoke(tmp_path):
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / "treasure.py"),
        f"hydra.run.dir={tmp_path}",
        "adaptable.iterations=2",
        "conservative.iterations=2",
        "adaptable.hidden_size=8",
        "ppo.num_envs=16",
        "eval.num_envs=2",
        "eval.every=1",
    ]
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT, timeout=120)
    summary = json.loads((tmp_path / "summary.json").read_text())
    names = {"optimal", "probe_reduce", "adaptable", "conservative"}
    assert set(summary["worlds"]) == set(WORLDS)
    assert all(set(v) == names for v in summary["worlds"].values())
    assert set(summary["average"]) == names
    assert summary["average"]["probe_reduce"] == 16.0 and summary["average"]["optimal"] == 20.0
    for png in ("learning_curves.png", "cumulative_reward.png", "actions.png"):
        assert (tmp_path / png).stat().st_size > 1000
