"""The context of the adaptable policy in different learned worlds (paper Sec. 6.5, Fig. 11).

The paper draws 10,000 states from the offline data, rolls the adaptable policy out for 10 steps
in each of 10 ensemble members, and plots per step ``i`` and member the mean absolute context
``y_i = |z_i| / dim(Z)``: the curves coincide at the first step and separate after 4-5 steps,
i.e. ``z`` tells the dynamics models apart. :func:`rollout_contexts` makes those rollouts (all
members and states at once, one batched step at a time), :func:`context_statistics` gives ``y``
per step and member, a separation ratio (between-member share of the contexts' variance) and a
2-D PCA of the contexts at chosen steps.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_maple import keys as K
from torchrl_maple.deploy.policy import DeployedPolicy
from torchrl_maple.errors import ConfigError


def _check(policy: DeployedPolicy, model, members: torch.Tensor, horizon: int) -> None:
    if policy.extractor is None:
        raise ConfigError(
            "policy",
            policy.spec.algo,
            "has no context extractor: hidden states exist only for MAPLE's adaptable policy",
            "pass the policy of an algo=maple (or maple200) run",
        )
    if (model.obs_dim, model.act_dim) != (policy.spec.observation_dim, policy.spec.action_dim):
        raise ConfigError(
            "model",
            f"{model.obs_dim}/{model.act_dim}",
            f"world model dims differ from the policy's "
            f"{policy.spec.observation_dim}/{policy.spec.action_dim}",
            "pass the world model the policy was trained in",
        )
    if members.numel() == 0 or int(members.max()) >= model.num_members or int(members.min()) < 0:
        raise ConfigError(
            "members", members.tolist(), f"must be ids in [0, {model.num_members})", "pass [0, 1]"
        )
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ConfigError("horizon", horizon, "must be an integer >= 1", "pass horizon=10")


@torch.no_grad()
def rollout_contexts(
    policy: DeployedPolicy,
    model,
    starts: TensorDict,
    members,
    *,
    horizon: int = 10,
    deterministic: bool = True,
    clip_bounds: tuple[torch.Tensor, torch.Tensor] | None = None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Contexts ``z`` of rollouts from every start state in every member: ``[H, M, N, C]``.

    Args:
        policy: a recurrent :class:`DeployedPolicy`.
        model: the run's :class:`~torchrl_maple.world_model.gaussian.GaussianEnsemble`.
        starts: ``[N]`` with ``observation``, ``prev_action`` and the policy's recurrent state
            (``policy_hidden``, e.g. the offline data's, as training rollouts start).
        members: the ``M`` member ids to follow.
        horizon: steps ``H``; ``z`` at step ``i`` is the context the policy acts on at step i.
        clip_bounds: per-dim state bounds (the model env's), else no clipping.
    """
    members = torch.as_tensor(members, dtype=torch.long)
    _check(policy, model, members, horizon)
    n, m = starts.batch_size[0], members.numel()
    key = policy.hidden_key
    state = TensorDict(
        {
            K.OBSERVATION: starts[K.OBSERVATION].repeat(m, 1),
            K.PREV_ACTION: starts[K.PREV_ACTION].repeat(m, 1),
            key: starts[key].repeat(m, 1, 1),
            K.IS_INIT: torch.zeros(n * m, 1, dtype=torch.bool),
        },
        [n * m],
    )
    member = members.repeat_interleave(n)
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    contexts = []
    for _ in range(horizon):
        td = state.clone(False)
        with set_exploration_type(mode):
            policy.module(td)
        contexts.append(td[K.CONTEXT].reshape(m, n, -1))
        _, delta, _ = model.sample_step(
            td[K.OBSERVATION], td[K.ACTION], member, penalty_members=members, generator=generator
        )
        nxt = torch.nan_to_num(td[K.OBSERVATION] + delta)
        if clip_bounds is not None:
            nxt = nxt.clamp(clip_bounds[0], clip_bounds[1])
        state[K.OBSERVATION], state[K.PREV_ACTION] = nxt, td[K.ACTION]
        state[key] = td[K.NEXT, key]
    return torch.stack(contexts)


def pca_2d(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Project ``[P, C]`` on its first two principal axes: ``(coords [P, 2], explained [2])``."""
    centred = x - x.mean(0)
    _, s, v = torch.linalg.svd(centred, full_matrices=False)
    var = s**2
    k = min(2, v.shape[0])
    coords = centred @ v[:k].T
    if k < 2:
        coords = torch.cat([coords, coords.new_zeros(coords.shape[0], 2 - k)], 1)
    return coords, (var[:2] / var.sum().clamp_min(1e-12))


def context_statistics(
    contexts: torch.Tensor, pca_steps=(1, 5, 10), pca_points: int = 500, seed: int = 0
) -> dict:
    """``y = |z| / dim(z)`` per step and member, separation and PCA of ``[H, M, N, C]`` contexts.

    Returns a JSON-ready dict: ``y_mean`` and ``y_std`` ``[H][M]`` (over the N states),
    ``separation`` ``[H]`` (between-member variance / total variance of ``z``, 0 when every
    member gives the same contexts, 1 when each member's contexts are one point), and ``pca``
    per step in ``pca_steps`` (1-based): ``explained`` variance ratios and, for up to
    ``pca_points`` states per member, the 2-D coordinates ``[M][P][2]``.
    """
    h, m, n, _ = contexts.shape
    y = contexts.abs().mean(-1)  # [H, M, N]
    centre = contexts.mean((1, 2), keepdim=True)
    total = (contexts - centre).pow(2).sum(-1).mean((1, 2))
    between = (contexts.mean(2, keepdim=True) - centre).pow(2).sum(-1).mean((1, 2))
    separation = between / total.clamp_min(1e-12)
    gen = torch.Generator().manual_seed(seed)
    pick = torch.randperm(n, generator=gen)[: min(pca_points, n)]
    pca = {}
    for step in pca_steps:
        if not 1 <= step <= h:
            raise ValueError(f"pca step {step} is outside the rollout's steps 1..{h}")
        coords, explained = pca_2d(contexts[step - 1].reshape(m * n, -1))
        coords = coords.reshape(m, n, 2)[:, pick]
        pca[str(step)] = {"explained": explained.tolist(), "coords": coords.tolist()}
    return {
        "steps": list(range(1, h + 1)),
        "y_mean": y.mean(-1).tolist(),
        "y_std": y.std(-1).tolist() if n > 1 else torch.zeros(h, m).tolist(),
        "separation": separation.tolist(),
        "pca": pca,
    }
