"""Tabular reference policies of Treasure Explorer and their exact returns (paper Sec. 5.1).

- **Optimal policy** (knows the world): in the ghost and nothing worlds go right every time;
  in the treasure world go up every time.
- **Probe-reduce policy** (ideal adaptive): go up once to probe the unknown room; the object hit
  reduces the world set to one model; then act optimally for it.
- **Conservative policy**: never enter the unknown room (always right).

With the default rewards (apple ``1``, treasure ``10``, ghost ``-10``) and horizon ``5`` the
returns are: optimal ``5, 5, 50`` (ghost, nothing, treasure; average ``20``); probe-reduce
``-10 + 4 = -6, 0 + 4 = 4, 50`` (average ``16``); conservative ``5`` everywhere. With a uniform
prior over worlds, probe-reduce is the Bayes-optimal behaviour (:func:`bayes_optimal_return`).

Convention: the reward is paid at the step whose action hits the object; the return is the
undiscounted sum of the ``horizon`` rewards (the paper's "up-to-now cumulative rewards").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import cache

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_maple import keys as K
from torchrl_maple.envs.treasure import ACTION_DIM, OBJECTS, RIGHT, UP, WORLD, WORLDS

KINDS: tuple[str, ...] = ("optimal", "probe_reduce", "conservative")


def world_rewards(
    *, ghost_reward: float = -10.0, treasure_reward: float = 10.0, apple_reward: float = 1.0
) -> dict[str, float]:
    """Reward of "up" in each world and of "right" (the apple)."""
    return {
        "ghost": float(ghost_reward),
        "nothing": 0.0,
        "treasure": float(treasure_reward),
        "apple": float(apple_reward),
    }


def action_sequence(kind: str, world: str, horizon: int = 5) -> list[int]:
    """The deterministic actions (``RIGHT=0``, ``UP=1``) of a reference policy in a world."""
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}: choose one of {WORLDS}")
    if kind == "conservative":
        return [RIGHT] * horizon
    best = UP if world == "treasure" else RIGHT
    if kind == "optimal":
        return [best] * horizon
    if kind == "probe_reduce":
        return [UP] + [best] * (horizon - 1)
    raise ValueError(f"unknown reference policy {kind!r}: choose one of {KINDS}")


def step_rewards(actions: Sequence[int], world: str, rewards: Mapping[str, float]) -> list[float]:
    """Reward of each action in a world: the apple going right, the world's object going up."""
    return [rewards[world] if a == UP else rewards["apple"] for a in actions]


def reference_returns(
    *,
    ghost_reward: float = -10.0,
    treasure_reward: float = 10.0,
    apple_reward: float = 1.0,
    horizon: int = 5,
    world_probs: Sequence[float] | None = None,
) -> dict[str, dict]:
    """Exact returns of the three reference policies.

    Returns:
        ``{"worlds": {world: {kind: return}}, "average": {kind: expected return}}``, the average
        taken over worlds drawn from ``world_probs`` (default uniform).

    Examples:
        >>> reference_returns()["average"]
        {'optimal': 20.0, 'probe_reduce': 16.0, 'conservative': 5.0}
        >>> reference_returns(ghost_reward=-1.0)["worlds"]["ghost"]["probe_reduce"]
        3.0
    """
    rewards = world_rewards(
        ghost_reward=ghost_reward, treasure_reward=treasure_reward, apple_reward=apple_reward
    )
    probs = _probs(world_probs)
    worlds = {
        w: {k: sum(step_rewards(action_sequence(k, w, horizon), w, rewards)) for k in KINDS}
        for w in WORLDS
    }
    average = {k: sum(p * worlds[w][k] for w, p in zip(WORLDS, probs)) / sum(probs) for k in KINDS}
    return {"worlds": worlds, "average": average}


def bayes_optimal_return(
    *,
    ghost_reward: float = -10.0,
    treasure_reward: float = 10.0,
    apple_reward: float = 1.0,
    horizon: int = 5,
    world_probs: Sequence[float] | None = None,
) -> float:
    """Best expected return of any history-dependent policy when the world is unknown.

    Dynamic programming over the belief (the worlds consistent with the history, weighted by the
    prior): ``V(S, n) = max(r_apple + V(S, n-1), sum_{w in S} P(w|S) (r_w + V({w}, n-1)))``.
    """
    rewards = world_rewards(
        ghost_reward=ghost_reward, treasure_reward=treasure_reward, apple_reward=apple_reward
    )
    probs = dict(zip(WORLDS, _probs(world_probs)))

    @cache
    def value(worlds: frozenset, steps: int) -> float:
        if steps == 0:
            return 0.0
        mass = sum(probs[w] for w in worlds)
        right = rewards["apple"] + value(worlds, steps - 1)
        up = sum(probs[w] / mass * (rewards[w] + value(frozenset([w]), steps - 1)) for w in worlds)
        return max(right, up)

    support = frozenset(w for w in WORLDS if probs[w] > 0)
    return value(support, horizon)


def _probs(world_probs: Sequence[float] | None) -> list[float]:
    """Unnormalised world weights (divided by their sum where used, exact for equal weights)."""
    if world_probs is None:
        return [1.0] * len(WORLDS)
    probs = [float(p) for p in world_probs]
    if len(probs) != len(WORLDS) or min(probs) < 0 or sum(probs) <= 0:
        raise ValueError(f"world_probs must be 3 non-negative numbers for {WORLDS}, got {probs}")
    return probs


class _TabularRule(nn.Module):
    """Maps ``(observation, world)`` to a one-hot action for one reference policy."""

    def __init__(self, kind: str):
        super().__init__()
        if kind not in KINDS:
            raise ValueError(f"unknown reference policy {kind!r}: choose one of {KINDS}")
        self.kind = kind

    def forward(self, observation: torch.Tensor, world: torch.Tensor) -> torch.Tensor:
        shown = observation[..., : len(OBJECTS)].argmax(-1)
        if self.kind == "conservative":
            up = torch.zeros_like(shown, dtype=torch.bool)
        elif self.kind == "optimal":
            up = world == WORLDS.index("treasure")
        else:
            # probe at the start; afterwards only the treasure (seen in the last hit) is worth it.
            # After "right" the apple is shown, and then right stays optimal in every world.
            start, treasure = OBJECTS.index("start"), OBJECTS.index("treasure")
            up = (shown == start) | (shown == treasure)
        return torch.nn.functional.one_hot(up.long(), ACTION_DIM)


def tabular_policy(kind: str) -> TensorDictModule:
    """A reference policy that acts in :class:`TreasureExplorerEnv`.

    ``"optimal"`` is an oracle: it reads the true ``world`` from the state. ``"probe_reduce"``
    and ``"conservative"`` read only the observation.
    """
    return TensorDictModule(_TabularRule(kind), in_keys=[K.OBSERVATION, WORLD], out_keys=[K.ACTION])
