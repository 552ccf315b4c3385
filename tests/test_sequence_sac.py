"""The sequence-SAC loss checklist: who moves what, targets, masks, bootstrapping."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_maple.modules.actor_critic import make_actor, make_critic
from torchrl_maple.modules.context import ContextExtractor
from torchrl_maple.objectives import make_maple_loss
from torchrl_maple.objectives.sequence_sac import SequenceSACLoss, sequence_contexts

DO, DA, HID, CTX = 4, 2, 16, 3


def _loss(recurrent=True, gamma=0.9):
    torch.manual_seed(0)
    return make_maple_loss(
        DO,
        DA,
        context=recurrent,
        hidden_size=HID,
        context_dim=CTX,
        actor_hidden=(32, 32),
        critic_hidden=(32, 32),
        gamma=gamma,
    )


def _segments(b=6, t=5, lengths=None, seed=0):
    """Consistent segments: obs[t+1] == next_obs[t], prev_action[t+1] == action[t]."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, t + 1, DO, generator=g)
    act = torch.rand(b, t + 1, DA, generator=g) * 2 - 1
    prev = torch.cat([torch.zeros(b, 1, DA), act[:, :-1]], 1)
    lengths = torch.full((b,), t) if lengths is None else torch.as_tensor(lengths)
    valid = torch.arange(t).unsqueeze(0) < lengths.unsqueeze(1)
    steps = TensorDict(
        {
            "observation": obs[:, :t].clone(),
            "action": act[:, :t].clone(),
            "prev_action": prev[:, :t].clone(),
            "valid": valid,
            "policy_hidden": torch.randn(b, 1, HID, generator=g).unsqueeze(1).expand(b, t, 1, HID),
            "value_hidden": torch.randn(b, 1, HID, generator=g).unsqueeze(1).expand(b, t, 1, HID),
            "next": {
                "observation": obs[:, 1:].clone(),
                "reward": torch.randn(b, t, 1, generator=g),
                "terminated": torch.zeros(b, t, 1, dtype=torch.bool),
                "done": torch.zeros(b, t, 1, dtype=torch.bool),
            },
        },
        [b, t],
    )
    return steps


def _named_groups(loss):
    return {
        "actor_mlp": list(loss.sac.actor_network_params.values(True, True)),
        "policy_gru": list(loss.policy_context.parameters()),
        "critic_mlp": list(loss.sac.qvalue_network_params.values(True, True)),
        "value_gru": list(loss.value_context.parameters()),
        "alpha": [loss.sac.log_alpha],
    }


def _moved(loss, name):
    for p in loss.parameters():
        p.grad = None
    for p in loss.sac.qvalue_network_params.values(True, True):
        p.grad = None
    for p in loss.sac.actor_network_params.values(True, True):
        p.grad = None
    torch.manual_seed(1)
    loss(_segments())[name].backward()
    return {
        g: any(p.grad is not None and p.grad.abs().sum() > 0 for p in ps)
        for g, ps in _named_groups(loss).items()
    }


@pytest.mark.parametrize(
    ("name", "owners"),
    [
        ("loss_actor", {"actor_mlp", "policy_gru"}),
        ("loss_qvalue", {"critic_mlp", "value_gru"}),
        ("loss_alpha", {"alpha"}),
    ],
)
def test_each_loss_moves_only_its_own_parameters(name, owners):
    loss = _loss()
    moved = _moved(loss, name)
    assert {g for g, m in moved.items() if m} == owners


def test_targets_get_no_gradient_and_input_unchanged():
    loss = _loss()
    steps = _segments()
    before = steps.clone()
    out = loss(steps)
    (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
    for p in loss.sac.target_qvalue_network_params.values(True, True):
        assert not p.requires_grad and p.grad is None
    assert (steps == before).all()
    assert set(steps.keys(True)) == set(before.keys(True))


def test_masked_steps_contribute_nothing():
    loss = _loss()
    steps = _segments(lengths=[5, 3, 1, 4, 2, 5])
    garbage = steps.clone()
    pad = ~garbage["valid"]
    for key in ["observation", "action", "prev_action", ("next", "reward")]:
        value = garbage[key]
        value[pad] = 1e3 * torch.randn_like(value[pad])
    # the first padded step's own next state is never read either
    garbage["next", "observation"][pad] = float("nan")
    torch.manual_seed(3)
    a = loss(steps)
    torch.manual_seed(3)
    b = loss(garbage)
    for key in ["loss_actor", "loss_qvalue", "loss_alpha"]:
        torch.testing.assert_close(a[key], b[key])


def test_last_valid_step_bootstraps_from_real_next_state():
    loss = _loss()
    steps = _segments(b=2, t=5, lengths=[3, 5])
    # corrupt the padding after the last valid step (index 2 of segment 0)
    steps["observation"][0, 3:] = 0.0
    steps["prev_action"][0, 3:] = 0.0
    _, critic_td = loss.sac_inputs(steps)
    # reference: one GRU step on the real next input (s'_2, a_2) of the unpadded sequence
    full = _segments(b=2, t=5)  # same seed: same data before corruption
    _, z_next_full = sequence_contexts(loss.policy_context, full)
    _, zv_next_full = sequence_contexts(loss.value_context, full)
    torch.testing.assert_close(critic_td["next", "context"][0, 2], z_next_full[0, 2])
    torch.testing.assert_close(critic_td["next", "value_context"][0, 2], zv_next_full[0, 2])
    torch.testing.assert_close(
        critic_td["next", "observation"][0, 2], full["next", "observation"][0, 2]
    )


def test_td_target_matches_hand_computation():
    loss = _loss(recurrent=False, gamma=0.9)
    steps = _segments(b=4, t=1)
    steps["next", "terminated"][0] = True
    steps["next", "done"][0] = True
    steps["next", "done"][1] = True  # a time-limit truncation still bootstraps
    _, critic_td = loss.sac_inputs(steps)
    torch.manual_seed(5)
    target = loss.sac._compute_target_v2(critic_td)
    # hand: r + gamma * (1 - terminated) * (min_j Q'_j(s', a') - alpha log pi(a'|s'))
    torch.manual_seed(5)
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    from torchrl.objectives.sac import compute_rsample_log_prob

    nxt = critic_td["next"].copy()
    with (
        torch.no_grad(),
        set_exploration_type(ExplorationType.RANDOM),
        loss.sac.actor_network_params.to_module(loss.sac.actor_network),
    ):
        a_next, logp = compute_rsample_log_prob(loss.sac.actor_network.get_dist(nxt))
    nxt["action"] = a_next
    qs = []
    for j in range(2):
        with loss.sac.target_qvalue_network_params[j].to_module(loss.sac.qvalue_network):
            qs.append(loss.sac.qvalue_network(nxt.clone())["state_action_value"])
    v = torch.minimum(qs[0], qs[1]).squeeze(-1) - loss.sac._alpha * logp
    term = steps["next", "terminated"].squeeze(-1).float()
    hand = steps["next", "reward"].squeeze(-1) + 0.9 * (1 - term) * v
    torch.testing.assert_close(target, hand)
    torch.testing.assert_close(target[0], steps["next", "reward"][0].squeeze(-1))


def test_td_target_is_clamped_to_the_bounds_and_only_the_target():
    """``q_target_bounds`` clamps the TD target (the authors' code) and nothing else: the same
    sampled next actions give ``clamp(unclamped target)``; the critic loss regresses onto it."""
    from torchrl_maple.objectives import q_target_bounds

    for recurrent in (True, False):
        loss, steps = _loss(recurrent=recurrent), _segments()
        _, critic_td = loss.sac_inputs(steps)
        torch.manual_seed(3)
        free = loss.sac._compute_target_v2(critic_td)
        low, high = free.quantile(0.25).item(), free.quantile(0.75).item()
        loss.set_q_target_bounds((low, high))
        assert loss.q_target_bounds == (low, high)
        torch.manual_seed(3)
        clamped = loss.sac._compute_target_v2(critic_td)
        torch.testing.assert_close(clamped, free.clamp(low, high))
        assert (clamped != free).any() and (clamped == free).any()
        loss.set_q_target_bounds(None)
        torch.manual_seed(3)
        torch.testing.assert_close(loss.sac._compute_target_v2(critic_td), free)
        assert set(loss.state_dict()) == set(_loss(recurrent=recurrent).state_dict())
    with pytest.raises(ValueError, match="low < high"):
        loss.set_q_target_bounds((1.0, 1.0))
    # hand: rewards in [-2, 3], lambda 0.5, U <= 4, gamma 0.8 -> [(-2 - 2) / 0.2, 3 / 0.2]
    assert q_target_bounds(torch.tensor([[-2.0], [1.0], [3.0]]), 0.8, 0.5, 4.0) == pytest.approx(
        (-20.0, 15.0)
    )
    assert q_target_bounds(torch.tensor([1.0, 2.0]), 0.5, 1.0, None) == (float("-inf"), 4.0)
    assert q_target_bounds(torch.tensor([1.0, 2.0]), 0.5) == (2.0, 4.0)
    for bad in ((torch.tensor([1.0, float("nan")]), 0.9), (torch.tensor([1.0]), 1.0)):
        with pytest.raises(ValueError, match="Q target bounds"):
            q_target_bounds(*bad)


def test_one_step_changes_every_parameter_and_mopo_mode():
    for recurrent in (True, False):
        loss = _loss(recurrent=recurrent)
        groups = loss.parameter_groups()
        params = [p for g in groups.values() for p in g]
        before = [p.detach().clone() for p in params]
        opt = torch.optim.Adam(params, lr=1e-2)
        out = loss(_segments(t=5 if recurrent else 1))
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        # hand: d loss_alpha / d log_alpha = -(mean log pi + target entropy)
        grad = -(-out["entropy"] + loss.sac.target_entropy)
        torch.testing.assert_close(loss.sac.log_alpha.grad, grad, atol=1e-5, rtol=1e-4)
        opt.step()
        assert all(not torch.equal(a, p) for a, p in zip(before, params))
        # ... and Adam's first step moves log_alpha by exactly lr against the gradient's sign
        expected = -1e-2 * torch.sign(grad)
        torch.testing.assert_close(loss.sac.log_alpha.detach(), expected, atol=1e-6, rtol=0)


def test_loss_is_a_torchrl_loss_module_with_declared_keys():
    from torchrl.objectives import LossModule

    loss = _loss()
    assert isinstance(loss, LossModule)
    assert loss.recurrent_states == {"policy_hidden": (1, HID), "value_hidden": (1, HID)}
    steps = _segments(lengths=[5, 3, 1, 4, 2, 5])
    torch.manual_seed(3)
    ref = loss(steps)
    renamed = steps.clone()
    renamed.rename_key_("valid", "mask")
    renamed.rename_key_(("next", "reward"), ("next", "r"))
    loss.set_keys(valid="mask", reward="r")
    assert loss.tensor_keys.valid == "mask" and ("next", "r") in loss.in_keys
    torch.manual_seed(3)
    out = loss(renamed)
    for key in ["loss_actor", "loss_qvalue", "loss_alpha", "entropy", "valid_fraction"]:
        torch.testing.assert_close(out[key], ref[key])
    with pytest.raises(KeyError, match="lack"):
        loss(steps)  # the old names are no longer read
    with pytest.raises(ValueError, match="accepted"):
        loss.set_keys(nope="x")


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="both"):
        SequenceSACLoss(
            make_actor(DO, DA), make_critic(DO, DA), ContextExtractor(DO, DA), None, action_dim=DA
        )
    loss = _loss()
    with pytest.raises(ValueError, match=r"\[B, T\]"):
        loss(_segments()[:, 0])
    with pytest.raises(KeyError, match="lack"):
        loss(_segments().exclude("valid"))
    bad = _segments()
    bad["policy_hidden"] = torch.zeros(6, 5, 1, HID + 1)
    with pytest.raises(ValueError, match="policy_hidden"):
        loss(bad)
