"""The start-up check of the penalty: the data's mean ``r - lambda * clip(U)`` from the env's
own penalty, matched against a hand computation, and the recipe's warning where it is < 0."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict
from test_model_env import DA, DO, E, _hand_penalty, _stats, constant_model

from torchrl_maple.envs import EnsembleModelEnv, data_penalty_check, penalized_data_reward
from torchrl_maple.envs.penalty_check import describe

LOGVARS = (-1.0, 2.0, -3.0, 0.2)


def _env(coef, clip=None, over="all", bounds=None):
    return EnsembleModelEnv(
        constant_model(logvars=LOGVARS),
        stats=_stats(),
        termination="none",
        penalty_coef=coef,
        penalty_clip=clip,
        penalty_over=over,
        reward_bounds=bounds,
    )


@pytest.mark.parametrize(
    ("over", "members"), [("all", list(range(E))), ("elites", [1, 3])], ids=["all", "elites"]
)
def test_the_mean_penalized_reward_is_the_hand_computation(over, members):
    reward = torch.tensor([1.0, 2.0, 6.0])
    obs, act = torch.randn(3, DO), torch.randn(3, DA)
    u = float(_hand_penalty(constant_model(logvars=LOGVARS), members))
    check = penalized_data_reward(_env(0.5, over=over), obs, act, reward)
    assert check.reward == pytest.approx(3.0)
    assert check.penalty == pytest.approx(0.5 * u, rel=1e-5)
    assert check.penalized == pytest.approx(3.0 - 0.5 * u, rel=1e-5)
    assert check.break_even_coef == pytest.approx(3.0 / u, rel=1e-5)
    assert check.rows == 3 and check.penalty_coef == 0.5


def test_the_clip_of_u_and_the_reward_bounds_are_the_envs():
    reward = torch.tensor([1.0, 2.0, 6.0])
    obs, act = torch.zeros(3, DO), torch.zeros(3, DA)
    clipped = penalized_data_reward(_env(2.0, clip=0.5), obs, act, reward)
    assert clipped.penalty == pytest.approx(1.0)  # lambda 2 x clip 0.5 (U is above 0.5 here)
    bounded = penalized_data_reward(_env(2.0, clip=0.5, bounds=(0.5, 4.0)), obs, act, reward)
    # per row: 1 - 1 = 0 -> 0.5, 2 - 1 = 1, 6 - 1 = 5 -> 4: mean 5.5 / 3
    assert bounded.penalized == pytest.approx(5.5 / 3)


def test_mismatched_or_empty_inputs_are_refused():
    env = _env(1.0)
    with pytest.raises(ValueError, match="as many observations, actions and rewards"):
        penalized_data_reward(env, torch.zeros(3, DO), torch.zeros(2, DA), torch.zeros(3))
    with pytest.raises(ValueError, match="at least one"):
        penalized_data_reward(env, torch.zeros(0, DO), torch.zeros(0, DA), torch.zeros(0))


def _data(n=200):
    """Transitions of the stand-in model's shapes, rewards in [0, 2) (mean ~1)."""
    g = torch.Generator().manual_seed(0)
    td = TensorDict(
        {
            "observation": torch.randn(n, DO, generator=g),
            "action": torch.randn(n, DA, generator=g),
            ("next", "reward"): 2 * torch.rand(n, 1, generator=g),
        },
        [n],
    )
    return SimpleNamespace(data=td)


def test_a_negative_mean_gives_a_warning_with_the_break_even_coef():
    dataset = _data()
    low = data_penalty_check(_env(1000.0), dataset, rows=50)
    info, warning = describe(low, "mopo", "Pendulum-v1")
    assert low.rows == 50 and low.penalized < 0
    assert f"{low.penalized:.2f} a step" in info and warning is not None
    assert "ending an episode" in warning and f"below {low.break_even_coef:.3g}" in warning
    # just below the break-even coefficient the mean is positive: no warning
    fine = data_penalty_check(_env(0.9 * low.break_even_coef), dataset, rows=50)
    assert fine.penalized > 0 and describe(fine, "mopo", "Pendulum-v1")[1] is None
    none = data_penalty_check(_env(0.0), dataset)
    assert none.rows == 200 and none.penalty == 0.0 and none.break_even_coef is None
    # the same seed draws the same rows, another seed others
    env = _env(1.0)
    assert data_penalty_check(env, dataset, rows=50) == data_penalty_check(env, dataset, rows=50)
    assert data_penalty_check(env, dataset, rows=50, seed=1) != data_penalty_check(
        env, dataset, rows=50
    )


def test_data_whose_reward_is_negative_already_get_no_warning():
    """Random data (mean reward < 0): the penalty is not what makes an early end pay."""
    dataset = _data()
    dataset.data["next", "reward"] -= 5.0
    check = data_penalty_check(_env(1.0), dataset)
    assert check.reward < 0 and check.penalized < 0 and check.break_even_coef is None
    assert describe(check, "mopo", "Pendulum-v1")[1] is None
