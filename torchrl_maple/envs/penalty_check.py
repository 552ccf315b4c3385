"""Is acting like the data worth more than ending the episode? A start-up check of the penalty.

MAPLE and MOPO train their policy on the penalized reward ``r - lambda * clip(U)`` of the model
env (MAPLE Alg. 1 and Sec. 4.3, MOPO Sec. 4), and a state after a termination is worth 0. When
the data's own transitions earn a negative penalized reward on average, ending an episode early
is worth more to that objective than acting like the data: a policy that falls on purpose is
optimal for it. Measured here on a Walker2d-v5 medium dataset: MOPO's walker2d setting
(lambda = 5, with ``U`` ~2.5 on the data) makes walking like the data worth -9 a step, and its
policy falls within 10 steps from most starts (docs/results/policy_horizon/README.md).

:func:`data_penalty_check` measures that mean on a sample of the data with the env's own
penalty (its members, clip and reward bounds); the recipes log it and warn when the penalty
turns the data's positive mean reward negative.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchrl_maple.envs.model_env import EnsembleModelEnv


@dataclass(frozen=True)
class PenalizedDataReward:
    """Means over the checked transitions of the data's reward ``r``, of ``lambda * clip(U)``
    and of the penalized reward the model env would give them (after its reward bounds)."""

    reward: float
    penalty: float
    penalized: float
    rows: int
    penalty_coef: float

    @property
    def break_even_coef(self) -> float | None:
        """The ``lambda`` at which the mean ``r - lambda * clip(U)`` (before the reward bounds)
        is 0; None where there is no penalty or the data's mean reward is not positive."""
        if self.penalty <= 0 or self.penalty_coef <= 0 or self.reward <= 0:
            return None
        return self.reward * self.penalty_coef / self.penalty


def penalized_data_reward(
    env: EnsembleModelEnv,
    observation: torch.Tensor,
    action: torch.Tensor,
    reward: torch.Tensor,
) -> PenalizedDataReward:
    """The env's penalty on the given transitions ``[N, do]``, ``[N, da]``, ``[N]`` or
    ``[N, 1]``, with their real reward in place of the model's sample."""
    device = env.device
    obs = observation.reshape(-1, env.model.obs_dim).to(device, torch.float32)
    act = action.reshape(-1, env.model.act_dim).to(device, torch.float32)
    real = reward.reshape(-1, 1).to(device, torch.float32)
    if not (len(obs) == len(act) == len(real)) or len(obs) == 0:
        raise ValueError(
            f"penalized_data_reward needs as many observations, actions and rewards, at least "
            f"one (got {len(obs)}, {len(act)}, {len(real)})"
        )
    members = env.penalty_members
    member = torch.full((len(obs),), int(members[0]) if members is not None else 0, device=device)
    with torch.no_grad():
        _, _, std_norm = env.model.sample_step(
            obs, act, member, penalty_members=members, precision=env.precision
        )
    penalty, penalized = env.penalize(real, std_norm)
    return PenalizedDataReward(
        reward=float(real.mean()),
        penalty=float(env.penalty_coef * penalty.mean()),
        penalized=float(penalized.mean()),
        rows=len(obs),
        penalty_coef=env.penalty_coef,
    )


def data_penalty_check(
    env: EnsembleModelEnv, dataset, rows: int = 10_000, seed: int = 0
) -> PenalizedDataReward:
    """:func:`penalized_data_reward` on ``rows`` transitions of an
    :class:`~torchrl_maple.data.OfflineDataset` drawn with ``seed`` (all of them if fewer)."""
    data = dataset.data
    n = data.batch_size[0]
    if n > rows:
        picks = torch.randperm(n, generator=torch.Generator().manual_seed(seed))[:rows]
        data = data[picks]
    return penalized_data_reward(env, data["observation"], data["action"], data["next", "reward"])


def describe(check: PenalizedDataReward, algo: str, env_id: str) -> tuple[str, str | None]:
    """The info line of a check, and a warning line where the penalty turns the data's positive
    mean reward negative (data whose reward is negative already, e.g. random data, get none:
    there the penalty is not what makes an early end pay)."""
    info = (
        f"{algo}: the data's own transitions earn r - lambda*U = {check.penalized:.2f} a step "
        f"(r {check.reward:.2f}, lambda*U {check.penalty:.2f}; {check.rows} transitions)"
    )
    if check.penalized >= 0 or check.reward <= 0:
        return info, None
    advice = ""
    if check.break_even_coef is not None:
        below, now = check.break_even_coef, check.penalty_coef
        advice = f"; a penalty_coef below {below:.3g} (now {now:g}) keeps it above 0"
    warning = (
        f"{algo}: acting like the data is worth less than ending an episode under this "
        f"objective ({check.penalized:.2f} a step against 0 after a termination of the "
        f"{env_id} model env): a policy that ends its episodes early is optimal for it{advice}"
    )
    return info, warning
