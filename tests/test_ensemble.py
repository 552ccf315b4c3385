"""The vectorised ensemble, the Gaussian dynamics model and its loss."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch.nn import functional as F

from torchrl_maple.world_model import (
    EnsembleLinear,
    EnsembleMLP,
    GaussianEnsemble,
    ensemble_td_module,
)
from torchrl_maple.world_model.loss import DynamicsLoss


def _batch(e, b, do=3, da=2):
    return TensorDict(
        {
            "observation": torch.randn(e, b, do),
            "action": torch.randn(e, b, da),
            "next": {"observation": torch.randn(e, b, do), "reward": torch.randn(e, b, 1)},
        },
        [e, b],
    )


def test_ensemble_linear_matches_per_member_linear():
    torch.manual_seed(0)
    layer = EnsembleLinear(4, 3, num_members=5)
    layer.bias.data.normal_()
    x = torch.randn(7, 4)
    shared = layer(x)
    xs = torch.randn(5, 7, 4)
    separate = layer(xs)
    for e in range(5):  # reference: each member as its own linear map
        torch.testing.assert_close(shared[e], x @ layer.weight[e] + layer.bias[e])
        torch.testing.assert_close(separate[e], xs[e] @ layer.weight[e] + layer.bias[e])


def test_ensemble_linear_rejects_bad_shapes():
    layer = EnsembleLinear(4, 3, num_members=5)
    with pytest.raises(ValueError, match="4 input features"):
        layer(torch.zeros(2, 5))
    with pytest.raises(ValueError, match=r"\[5, B, 4\]"):
        layer(torch.zeros(3, 2, 4))
    with pytest.raises(ValueError, match="num_members"):
        EnsembleLinear(4, 3, num_members=0)
    with pytest.raises(ValueError, match="num_members must be >= 1"):
        GaussianEnsemble(3, 2, num_members=0)
    with pytest.raises(ValueError, match="layers >= 1"):
        GaussianEnsemble(3, 2, num_members=2, layers=0)


def test_mlp_inplace_silu_under_no_grad_matches_autograd_path():
    mlp = EnsembleMLP(5, 2, num_members=3, hidden=16, layers=3)
    x = torch.randn(3, 10, 5)
    with torch.no_grad():
        fast = mlp(x)
    torch.testing.assert_close(fast, mlp(x).detach())


@pytest.mark.parametrize("members", [1, 7, 200])
def test_any_ensemble_size(members):
    model = GaussianEnsemble(3, 2, num_members=members, hidden=8, layers=2)
    mean, logvar = model(torch.zeros(4, 3), torch.zeros(4, 2))
    assert mean.shape == logvar.shape == (members, 4, 4)
    assert model.elites.numel() == max(1, int(members / 7 * 5))


def test_one_optimizer_step_changes_every_parameter():
    torch.manual_seed(0)
    model = GaussianEnsemble(3, 2, num_members=4, hidden=16, layers=3)
    loss_fn = DynamicsLoss(model)
    before = {k: v.detach().clone() for k, v in model.named_parameters()}
    optim = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = loss_fn(_batch(4, 32))
    (losses["loss_nll"] + losses["loss_logvar_bounds"] + losses["loss_weight_decay"]).backward()
    optim.step()
    for name, p in model.named_parameters():
        changed = (p.detach() != before[name]).flatten(1) if p.dim() > 1 else p != before[name]
        assert changed.any(-1).all(), f"{name} did not change for every member"


def test_loss_equals_hand_computation():
    torch.manual_seed(1)
    model = GaussianEnsemble(3, 2, num_members=2, hidden=8, layers=2)
    td = _batch(2, 5)
    out = DynamicsLoss(model)(td)
    mean, logvar = model(td["observation"], td["action"])
    target = torch.cat([td["next", "reward"], td["next", "observation"] - td["observation"]], -1)
    nll = 0.0
    for e in range(2):
        nll += (((mean[e] - target[e]) ** 2) * torch.exp(-logvar[e]) + logvar[e]).mean()
    torch.testing.assert_close(out["loss_nll"], nll)
    torch.testing.assert_close(
        out["loss_logvar_bounds"], 0.01 * (model.max_logvar.sum() - model.min_logvar.sum())
    )
    decays = [2.5e-5, 5e-5, 1e-4]
    wd = sum(c * 0.5 * (lin.weight**2).sum() for c, lin in zip(decays, model.trunk.linear_layers))
    torch.testing.assert_close(out["loss_weight_decay"], wd)


def test_logvar_soft_bounds_and_normaliser():
    model = GaussianEnsemble(1, 1, num_members=1, hidden=4, layers=1)
    lv = torch.tensor([[[-50.0, 0.0]], [[50.0, 0.0]]]).reshape(2, 1, 2)
    bounded = model.bound_logvar(lv)
    assert (bounded >= -10 - 1e-4).all() and (bounded <= 0.5 + 1e-4).all()
    hand = 0.5 - F.softplus(0.5 - lv)
    torch.testing.assert_close(bounded, -10 + F.softplus(hand + 10))
    model.set_normalizer((torch.tensor([1.0, 2.0]), torch.tensor([2.0, 0.0])))
    assert model.input_std.tolist() == [2.0, 1.0]  # a zero std becomes 1
    with pytest.raises(ValueError, match="obs_dim"):
        model.set_normalizer((torch.zeros(3), torch.ones(3)))


@pytest.mark.parametrize("block", [1, 2, 20])
def test_sample_step_penalty_and_sample_equal_hand_computation(block):
    torch.manual_seed(2)
    model = GaussianEnsemble(3, 2, num_members=5, hidden=16, layers=2)
    obs, act = torch.randn(37, 3), torch.randn(37, 2)
    member = torch.randint(0, 5, (37,))
    reward, delta, norm = model.sample_step(
        obs,
        act,
        member,
        chunk_size=8,
        member_block=block,
        generator=torch.Generator().manual_seed(3),
    )
    mean, logvar = model(obs, act)
    rows = torch.arange(37)
    hand_norm = torch.sqrt(torch.exp(logvar).sum(-1)).max(0).values
    torch.testing.assert_close(norm.squeeze(-1), hand_norm, rtol=1e-5, atol=1e-6)
    noise = torch.randn(37, 4, generator=torch.Generator().manual_seed(3))
    hand = mean[member, rows] + torch.exp(0.5 * logvar[member, rows]) * noise
    torch.testing.assert_close(torch.cat([reward, delta], -1), hand, rtol=1e-5, atol=1e-5)
    elites = torch.tensor([1, 3])
    member = elites[torch.randint(0, 2, (37,))]
    _, _, norm_e = model.sample_step(obs, act, member, penalty_members=elites, member_block=block)
    torch.testing.assert_close(
        norm_e.squeeze(-1),
        torch.sqrt(torch.exp(logvar[elites]).sum(-1)).max(0).values,
        rtol=1e-5,
        atol=1e-6,
    )
    with pytest.raises(ValueError, match="outside penalty_members"):
        model.sample_step(obs, act, torch.zeros(37, dtype=torch.long), penalty_members=elites)


def test_tensordict_face():
    model = GaussianEnsemble(3, 2, num_members=4, hidden=8, layers=1)
    face = ensemble_td_module(model)
    td = face(
        TensorDict({"observation": torch.randn(2, 5, 3), "action": torch.randn(2, 5, 2)}, [2, 5])
    )
    mean, _ = model(td["observation"].reshape(10, 3), td["action"].reshape(10, 2))
    assert td["pred_mean"].shape == (2, 5, 4, 4)
    torch.testing.assert_close(td["pred_mean"][1, 2], mean[:, 7])
    with pytest.raises(ValueError, match="observation"):
        model(torch.zeros(2, 4), torch.zeros(2, 2))
