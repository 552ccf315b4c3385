"""InvertedDoublePendulum's changed worlds of the claims suite against the rule that chose them
(docs/results/claims_cpu/README.md): the shipped expert snapshot, deterministic, keeps at least
half of its original-world return in the harder world (the world stays solvable) and loses at
most 5 % in the easier one. A few of the rule's 20 episodes (seeds 0..2), ~10 s."""

from __future__ import annotations

import numpy as np
import pytest

from torchrl_maple.behavior.manifest import snapshot_file
from torchrl_maple.behavior.policy import SnapshotPolicy
from torchrl_maple.envs import make_perturbed_env
from torchrl_maple.envs.perturb import CLAIMS_CPU_WORLDS

ENV_ID = "InvertedDoublePendulum-v5"
SEEDS = (0, 1, 2)


def _returns(spec) -> list[float]:
    policy = SnapshotPolicy(snapshot_file(ENV_ID, "expert"), deterministic=True)
    env = make_perturbed_env(ENV_ID, spec)
    returns = []
    for seed in SEEDS:
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total, done = total + reward, terminated or truncated
        returns.append(total)
    env.close()
    return returns


@pytest.fixture(scope="module")
def original() -> float:
    returns = _returns(None)
    assert min(returns) > 9000  # the expert balances every episode to the ceiling
    return float(np.mean(returns))


def test_idp_worlds_are_the_second_choice():
    assert CLAIMS_CPU_WORLDS[ENV_ID] == {"harder": "gravity:2", "easier": "gravity:0.5"}


@pytest.mark.parametrize(("world", "kept"), [("harder", 0.5), ("easier", 0.95)])
def test_the_expert_keeps_its_return_as_the_rule_requires(original, world, kept):
    changed = float(np.mean(_returns(CLAIMS_CPU_WORLDS[ENV_ID][world])))
    assert changed >= kept * original, f"{world}: {changed:.1f} of {original:.1f}"
