"""Termination rules of model rollouts, keyed by environment family (MOPO/MAPLE ``static_fns``).

A rule maps ``(obs [N, do], act [N, da], next_obs [N, do]) -> terminated [N, 1]`` (bool) and is
applied to the *unclipped* predicted next state (MAPLE App. B.2.2). Users can add their own with
:func:`register_termination`.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from torchrl_maple.data.scores import env_family

TerminationFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def _finite_and_bounded(next_obs: torch.Tensor, bound: float = 100.0) -> torch.Tensor:
    """``[N]``: the state is finite and every ``|s'| < bound`` (shared by the MuJoCo rules)."""
    return torch.isfinite(next_obs).all(-1) & (next_obs.abs() < bound).all(-1)


def hopper_termination(
    obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor
) -> torch.Tensor:
    """Done unless finite, all ``|s'| < 100``, height ``s'[0] > 0.7``, ``|angle s'[1]| < 0.2``."""
    height, angle = next_obs[:, 0], next_obs[:, 1]
    healthy = _finite_and_bounded(next_obs) & (height > 0.7) & (angle.abs() < 0.2)
    return (~healthy).unsqueeze(-1)


def walker2d_termination(
    obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor
) -> torch.Tensor:
    """Done unless finite, all ``|s'| < 100``, ``0.8 < height < 2.0`` and ``-1 < angle < 1``."""
    height, angle = next_obs[:, 0], next_obs[:, 1]
    healthy = (
        _finite_and_bounded(next_obs)
        & (height > 0.8)
        & (height < 2.0)
        & (angle > -1.0)
        & (angle < 1.0)
    )
    return (~healthy).unsqueeze(-1)


def halfcheetah_termination(
    obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor
) -> torch.Tensor:
    """Done only if some ``|s'| >= 100`` (or the state is not finite)."""
    return (~_finite_and_bounded(next_obs)).unsqueeze(-1)


def inverted_double_pendulum_termination(
    obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor
) -> torch.Tensor:
    """Done when the tip's height ``y <= 1`` (gymnasium's InvertedDoublePendulum-v5), or the
    state is not finite or some ``|s'| >= 100``.

    Both poles are 0.6 long and hinged at height 0, so ``y = 0.6 cos(t1) + 0.6 cos(t1 + t2)``
    with ``cos(t1 + t2) = c1 c2 - s1 s2`` from the observation
    ``[x, s1, s2, c1, c2, dx, dt1, dt2, f]`` (``[N, 9]``).
    """
    s1, s2, c1, c2 = next_obs[:, 1], next_obs[:, 2], next_obs[:, 3], next_obs[:, 4]
    tip_height = 0.6 * c1 + 0.6 * (c1 * c2 - s1 * s2)
    healthy = _finite_and_bounded(next_obs) & (tip_height > 1.0)
    return (~healthy).unsqueeze(-1)


def bounded_only_termination(
    obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor
) -> torch.Tensor:
    """Pendulum-v1 (``|s'| <= 8``) and Swimmer-v5 (``|s'|`` ~7 at most, at full control) have no
    terminal state: done only if the model's state is not finite or some ``|s'| >= 100``
    (:func:`halfcheetah_termination`'s rule)."""
    return halfcheetah_termination(obs, act, next_obs)


def arm_termination(obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    """The arms (Reacher-v5, Pusher-v5) have no terminal state: done only if the model's state is
    not finite or some ``|s'| >= 1000``. Not :func:`halfcheetah_termination`'s 100: Reacher's
    motor held at full control (gear 200 against damping 1) spins the arm to ~126 rad/s within
    one 50-step episode, a real state."""
    return (~_finite_and_bounded(next_obs, bound=1000.0)).unsqueeze(-1)


def mountain_car_termination(
    obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor
) -> torch.Tensor:
    """MountainCarContinuous-v0: done at the goal, position ``s'[0] >= 0.45`` with velocity
    ``s'[1] >= 0`` (gymnasium's ``goal_position`` and ``goal_velocity``), or if not finite."""
    goal = (next_obs[:, 0] >= 0.45) & (next_obs[:, 1] >= 0.0)
    return (goal | ~torch.isfinite(next_obs).all(-1)).unsqueeze(-1)


def never_terminate(obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    """Never done (the state bounds of the model env still terminate)."""
    return torch.zeros(next_obs.shape[0], 1, dtype=torch.bool, device=next_obs.device)


TERMINATION_RULES: dict[str, TerminationFn] = {
    "hopper": hopper_termination,
    "walker2d": walker2d_termination,
    "halfcheetah": halfcheetah_termination,
    "inverteddoublependulum": inverted_double_pendulum_termination,
    "pendulum": bounded_only_termination,
    "reacher": arm_termination,
    "pusher": arm_termination,
    "mountaincarcontinuous": mountain_car_termination,
    "swimmer": bounded_only_termination,
    "none": never_terminate,
}
"""Family name -> rule; add others (``ant``, ...) with :func:`register_termination`."""


def register_termination(family: str, fn: TerminationFn, *, overwrite: bool = False) -> None:
    """Add a rule for an env family (``"hopper"``), or for a full name."""
    key = family.lower()
    if key in TERMINATION_RULES and not overwrite:
        raise KeyError(
            f"a termination rule for {family!r} exists; pass overwrite=True to replace it"
        )
    TERMINATION_RULES[key] = fn


def get_termination(name: str | TerminationFn) -> TerminationFn:
    """The rule for ``name``: a family (``"halfcheetah"``), an env/dataset id
    (``"HalfCheetah-v5"``, ``"hopper-medium-v2"``), or a callable returned as is."""
    if callable(name):
        return name
    key = str(name).lower()
    if key in TERMINATION_RULES:
        return TERMINATION_RULES[key]
    family = env_family(key)
    if family in TERMINATION_RULES:
        return TERMINATION_RULES[family]
    raise KeyError(
        f"no termination rule for {name!r} (known: {sorted(TERMINATION_RULES)}); "
        "add one with torchrl_maple.envs.register_termination(family, fn) or pass a callable"
    )
