"""TD3+BC's update in the reference's order (Fujimoto & Gu's ``TD3_BC.train``): the critic steps,
then, on the actor's steps, the actor's loss is computed against the critic just stepped; and
the one-step path's lazy actor (computed only when applied: the same weights as the eager one)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tiny_parts import random_transitions

from torchrl_maple.baselines import make_baseline
from torchrl_maple.baselines.trainer import (
    GroupedLoss,
    LeanOptimizationStepper,
    SequentialOptimizationStepper,
)
from torchrl_maple.errors import ConfigError

STEPS = 6


def _batches(steps: int = STEPS) -> list[TensorDict]:
    gen = torch.Generator().manual_seed(3)
    return [random_transitions(8, 3, 2, gen) for _ in range(steps)]


def _baseline():
    return make_baseline("td3bc", 3, 2, hparams={"hidden": [16]}, seed=0)


def _ours(sequential: bool, lazy: bool = True) -> tuple[list[torch.Tensor], list[TensorDict]]:
    b = _baseline()
    grouped = GroupedLoss(b, lazy=lazy)
    opt = torch.optim.Adam([{"params": g.params, "lr": g.lr} for g in b.groups.values()])

    class _T:  # the attributes the steppers read from a trainer
        optimizer = opt
        record_finite = staticmethod(lambda losses: None)

        @staticmethod
        def compute_loss(batch):
            return grouped(batch)

    stepper = (
        SequentialOptimizationStepper(grouped, b.step_order)
        if sequential
        else LeanOptimizationStepper()
    )
    torch.manual_seed(11)  # the target policy noise
    logged = []
    for step, batch in enumerate(_batches(), 1):
        grouped.step = step
        logged.append(stepper.step(_T, batch))
        if step % b.target_every == 0:
            b.target_updater.step()
    return [p.detach().clone() for p in b.loss.parameters()], logged


def _by_hand() -> list[torch.Tensor]:
    """Fujimoto & Gu's loop on the same TorchRL loss: a critic Adam and an actor Adam."""
    b = _baseline()
    critic = torch.optim.Adam(b.groups["qvalue"].params, lr=b.groups["qvalue"].lr)
    actor = torch.optim.Adam(b.groups["actor"].params, lr=b.groups["actor"].lr)
    torch.manual_seed(11)
    for step, batch in enumerate(_batches(), 1):
        critic_loss, _ = b.loss.qvalue_loss(batch)
        critic.zero_grad()
        critic_loss.backward()
        critic.step()
        if step % 2 == 0:
            actor_loss, _ = b.loss.actor_loss(batch)  # against the critic just stepped
            actor.zero_grad()
            actor_loss.backward()
            actor.step()
            b.target_updater.step()
    return [p.detach().clone() for p in b.loss.parameters()]


def test_td3bc_declares_the_critic_then_the_actor():
    assert _baseline().step_order == ("qvalue", "actor")
    assert make_baseline("iql", 3, 2, seed=0).step_order == ()


def test_sequential_step_matches_the_reference_loop_by_hand():
    ours, _ = _ours(sequential=True)
    reference = _by_hand()
    assert len(ours) == len(reference)
    for a, b in zip(ours, reference):
        torch.testing.assert_close(a, b)


def test_the_one_step_update_differs_from_the_reference():
    """The test above can fail: the earlier update (both losses before one step) moves the
    actor elsewhere, because its loss read the critic before the critic's step."""
    simultaneous, _ = _ours(sequential=False)
    reference = _by_hand()
    assert any(not torch.allclose(a, b) for a, b in zip(simultaneous, reference))


def test_sequential_step_logs_both_losses_at_every_update():
    _, logged = _ours(sequential=True)
    for out in logged:
        assert {"loss_actor", "loss_qvalue", "lmbd"} <= set(out.keys())
        assert all(not v.requires_grad for v in out.values())
    # the actor's loss changes only on its own steps (2, 4, 6)
    actor = [float(out["loss_actor"]) for out in logged]
    assert actor[2] == actor[1] and actor[4] == actor[3]


def test_lazy_one_step_update_gives_the_eager_weights():
    lazy, _ = _ours(sequential=False, lazy=True)
    eager, _ = _ours(sequential=False, lazy=False)
    assert len(lazy) == len(eager)
    for a, b in zip(lazy, eager):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize("sequential", [False, True])
def test_the_actor_loss_is_computed_on_its_steps_only(monkeypatch, sequential):
    b = _baseline()
    grouped, calls = GroupedLoss(b), []
    original = b.loss.actor_loss
    monkeypatch.setattr(b.loss, "actor_loss", lambda td: calls.append(1) or original(td))
    opt = torch.optim.Adam([{"params": g.params, "lr": g.lr} for g in b.groups.values()])
    stepper = SequentialOptimizationStepper(grouped, b.step_order) if sequential else None
    for step, batch in enumerate(_batches(5), 1):
        grouped.step = step
        if sequential:
            trainer = type("T", (), {"optimizer": opt, "record_finite": lambda self, losses: None})
            stepper.step(trainer(), batch)
        else:
            grouped(batch)
    # update 1 computes it once for the record (no earlier value to repeat), then updates 2, 4
    assert len(calls) == 3


@pytest.mark.parametrize("order", [("qvalue",), ("qvalue", "actor", "actor"), ("qvalue", "x")])
def test_a_step_order_that_does_not_name_each_group_once_is_refused(order):
    grouped = GroupedLoss(_baseline())
    with pytest.raises(ConfigError, match="each group once"):
        SequentialOptimizationStepper(grouped, order)


def test_a_group_without_its_own_method_cannot_step_in_turn():
    grouped = GroupedLoss(_baseline(), lazy=False)
    with pytest.raises(ConfigError, match="no loss method of its own"):
        grouped.forward_group("actor", _batches(1)[0])
