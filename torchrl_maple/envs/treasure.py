"""Treasure Explorer, the paper's toy verification of probe-reduce (Sec. 5, Figs. 3-4).

Three rooms: the agent starts in the lower-left room and chooses "right" (the lower-right room,
an apple, ``r = 1``) or "up" (the upper-left room, whose object is unknown). It hits the object in
that room, gets its reward and is back in the lower-left room at once. The agent makes
``horizon = 5`` decisions. Three worlds (dynamics models, Fig. 4) are possible for the unknown
room: ghost (the paper gives both ``-1`` and ``-10``; default ``-10``, the value of its
discussion), nothing (``0``) and treasure (``+10``).

The observation is the object just hit (one-hot over ``start, apple, ghost, nothing, treasure``)
and the fraction of the horizon used, so the history ``(o_0, a_0, o_1, ...)`` identifies the
world after the first "up". ``prev_action`` (one-hot, zeros at the start) is written too, for the
context extractor. The true world index is kept in the state (``"world"``); policies must not
read it (only the oracle reference does, and the evaluation uses it to group results).

The environment is batched (``batch_size = [num_envs]``) and stateless: its state (``world``,
``step_count``) lives in the tensordict.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from torchrl_maple import keys as K

WORLDS: tuple[str, ...] = ("ghost", "nothing", "treasure")
"""The three possible objects of the unknown room, in world-index order."""
OBJECTS: tuple[str, ...] = ("start", "apple", "ghost", "nothing", "treasure")
"""What the observation can show: nothing hit yet (start), then the object just hit."""
RIGHT, UP = 0, 1
"""Action indices (the action is one-hot over ``(right, up)``)."""
WORLD = "world"
"""State key: index of the deployed world in :data:`WORLDS`."""
OBSERVATION_DIM = len(OBJECTS) + 1
ACTION_DIM = 2


def _check_world(world: str) -> int:
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}: choose one of {WORLDS}")
    return WORLDS.index(world)


class TreasureExplorerEnv(EnvBase):
    """Batched Treasure Explorer (paper Sec. 5.1, Fig. 3).

    Args:
        num_envs: how many environments step at once (the batch size).
        ghost_reward: reward of hitting the ghost (paper: ``-1`` in Sec. 5.1, ``-10`` in the
            optimal-policy discussion; default ``-10``).
        treasure_reward: reward of the treasure (paper: ``10``).
        apple_reward: reward of the apple (paper: ``1``).
        horizon: decisions per episode (paper: ``5``).
        world: deploy a fixed world (``"ghost"``, ``"nothing"`` or ``"treasure"``); ``None`` draws
            one per episode from ``world_probs``.
        world_probs: probabilities of the three worlds (default uniform, as in the paper).
        device: torch device.
        seed: seed of the world draws.

    Examples:
        >>> env = TreasureExplorerEnv(4, world="treasure")
        >>> td = env.rollout(5, lambda td: td.set("action", torch.tensor([[0, 1]] * 4)))
        >>> td["next", "reward"].sum(1).squeeze(-1).tolist()
        [50.0, 50.0, 50.0, 50.0]
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        ghost_reward: float = -10.0,
        treasure_reward: float = 10.0,
        apple_reward: float = 1.0,
        horizon: int = 5,
        world: str | None = None,
        world_probs: Sequence[float] | None = None,
        device: str | torch.device = "cpu",
        seed: int | None = None,
    ):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.horizon = int(horizon)
        self.rewards = {
            "ghost": float(ghost_reward),
            "nothing": 0.0,
            "treasure": float(treasure_reward),
            "apple": float(apple_reward),
        }
        self.fixed_world = None if world is None else _check_world(world)
        self.world_probs = self._check_probs(world_probs)
        # reward of "up" in each world, indexed by world id
        self._up_reward = torch.tensor([self.rewards[w] for w in WORLDS], device=self.device)
        self._rng = torch.Generator(device=self.device)
        self._make_specs()
        self.set_seed(0 if seed is None else int(seed))

    def _check_probs(self, world_probs: Sequence[float] | None) -> torch.Tensor:
        if world_probs is None:
            return torch.full((len(WORLDS),), 1.0 / len(WORLDS), device=self.device)
        probs = torch.as_tensor(world_probs, dtype=torch.float32, device=self.device)
        if probs.shape != (len(WORLDS),) or (probs < 0).any() or probs.sum() <= 0:
            raise ValueError(
                f"world_probs must be 3 non-negative numbers for {WORLDS} with a positive sum, "
                f"got {list(world_probs)}"
            )
        return probs / probs.sum()

    def _make_specs(self) -> None:
        b = self.batch_size
        self.observation_spec = Composite(
            {
                K.OBSERVATION: Bounded(0.0, 1.0, shape=(*b, OBSERVATION_DIM), device=self.device),
                K.PREV_ACTION: Bounded(0.0, 1.0, shape=(*b, ACTION_DIM), device=self.device),
                K.STEP_COUNT: Bounded(
                    0, self.horizon, shape=(*b, 1), dtype=torch.int64, device=self.device
                ),
            },
            shape=b,
        )
        self.state_spec = Composite(
            {WORLD: Categorical(len(WORLDS), shape=b, device=self.device)}, shape=b
        )
        self.action_spec = OneHot(ACTION_DIM, shape=(*b, ACTION_DIM), device=self.device)
        self.reward_spec = Unbounded(shape=(*b, 1), device=self.device)
        flag = Categorical(2, shape=(*b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            {K.DONE: flag, K.TERMINATED: flag.clone(), K.TRUNCATED: flag.clone()}, shape=b
        )

    def _observe(self, obj: torch.Tensor, action: torch.Tensor, t: torch.Tensor) -> dict:
        onehot = torch.nn.functional.one_hot(obj, len(OBJECTS)).float()
        obs = torch.cat([onehot, t.float() / self.horizon], -1)
        return {K.OBSERVATION: obs, K.PREV_ACTION: action.float(), K.STEP_COUNT: t}

    def _draw_worlds(self) -> torch.Tensor:
        n = self.batch_size[0]
        if self.fixed_world is not None:
            return torch.full((n,), self.fixed_world, dtype=torch.long, device=self.device)
        return torch.multinomial(self.world_probs, n, replacement=True, generator=self._rng)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.batch_size[0]
        world = self._draw_worlds()
        obj = torch.zeros(n, dtype=torch.long, device=self.device)
        t = torch.zeros(n, 1, dtype=torch.long, device=self.device)
        action = torch.zeros(n, ACTION_DIM, device=self.device)
        out = TensorDict({WORLD: world, **self._observe(obj, action, t)}, self.batch_size)
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is not None and not reset.all():
            # partial reset: keep the running state of the rows that are not reset
            keep = tensordict.select(*out.keys(), strict=False)
            if set(keep.keys()) == set(out.keys()):
                mask = reset.reshape(n)
                out = out.apply(lambda new, old: torch.where(_bcast(mask, new), new, old), keep)
        done = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        return out.update({K.DONE: done, K.TERMINATED: done.clone(), K.TRUNCATED: done.clone()})

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(K.ACTION)
        world = tensordict.get(WORLD)
        t = tensordict.get(K.STEP_COUNT) + 1
        up = action[..., UP].bool()
        # hit the apple (object 1) going right, the world's object (2 + world) going up
        obj = torch.where(up, 2 + world, torch.ones_like(world))
        reward = torch.where(up, self._up_reward[world], self.rewards["apple"]).unsqueeze(-1)
        terminated = t >= self.horizon
        out = TensorDict(
            {
                WORLD: world,
                **self._observe(obj, action, t),
                K.REWARD: reward,
                K.DONE: terminated,
                K.TERMINATED: terminated.clone(),
                K.TRUNCATED: torch.zeros_like(terminated),
            },
            self.batch_size,
        )
        return out

    def _set_seed(self, seed: int | None) -> None:
        self._rng.manual_seed(0 if seed is None else int(seed))


def _bcast(mask: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return mask.reshape(mask.shape + (1,) * (like.ndim - mask.ndim))
