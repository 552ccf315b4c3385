"""bf16 mixed precision: the fast path computes what the float32 path computes, within bf16's
error, and the pieces that must stay float32 do."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_maple.modules import make_actor, make_critic
from torchrl_maple.modules.mixed_precision import Float32Linear
from torchrl_maple.modules.twin_critic import BatchedQValue, supports_batched
from torchrl_maple.objectives.sequence_sac import SequenceSACLoss
from torchrl_maple.precision import autocast, check_precision, compute_dtype
from torchrl_maple.world_model import GaussianEnsemble


def test_check_precision_names_the_choices():
    assert check_precision("bf16") == "bf16"
    assert compute_dtype("fp32") is torch.float32
    with pytest.raises(ValueError, match="use 'auto' .*'bf16' or 'fp32'"):
        check_precision("float16")
    with pytest.raises(ValueError, match="precision"):
        GaussianEnsemble(3, 1, num_members=2, hidden=8, layers=1).sample_step(
            torch.zeros(2, 3), torch.zeros(2, 1), torch.zeros(2, dtype=torch.long), precision="x"
        )


@pytest.mark.parametrize("native", [True, False])
def test_auto_is_bf16_only_where_the_hardware_multiplies_bf16(monkeypatch, native):
    """``auto`` (the default) follows the hardware: bf16 with AMX-BF16/AVX512-BF16, else fp32,
    since emulated bf16 products are many times slower than float32; an explicit ``bf16`` on
    such hardware is kept, with one warning."""
    import warnings

    from torchrl_maple import precision as P

    monkeypatch.setattr(P, "fast_bf16", lambda kind="cpu": native)
    P._warn_emulated.cache_clear()
    assert P.DEFAULT_PRECISION == "auto"
    assert P.resolve_precision("auto") == ("bf16" if native else "fp32")
    assert P.compute_dtype("auto") is (torch.bfloat16 if native else torch.float32)
    with P.autocast("auto"):
        assert (torch.ones(2, 2) @ torch.ones(2, 2)).dtype == (
            torch.bfloat16 if native else torch.float32
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert P.resolve_precision("bf16") == "bf16" and P.resolve_precision("fp32") == "fp32"
        P.resolve_precision("bf16")
    emulated = [w for w in caught if "emulates" in str(w.message)]
    assert len(emulated) == (0 if native else 1)
    P._warn_emulated.cache_clear()


def test_fast_bf16_reads_the_cpus_feature_flags(monkeypatch):
    from torchrl_maple import precision as P

    P.fast_bf16.cache_clear()
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True)
    assert P.fast_bf16("cpu") is True
    P.fast_bf16.cache_clear()
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    assert P.fast_bf16("cpu") is False and P.fast_bf16("mps") is False
    P.fast_bf16.cache_clear()


def test_float32_linear_is_float32_under_autocast():
    torch.manual_seed(0)
    ref = nn.Linear(6, 3)
    layer = Float32Linear.from_linear(ref)
    assert layer.weight is ref.weight  # shared, state dicts unchanged
    x = torch.randn(5, 6)
    with autocast("bf16"):
        out = layer(x.bfloat16())
        plain = ref(x)
    assert out.dtype == torch.float32 and plain.dtype == torch.bfloat16
    torch.testing.assert_close(out, ref(x.bfloat16().float()))


def _trained_like_ensemble(members=6):
    torch.manual_seed(0)
    model = GaussianEnsemble(5, 2, num_members=members, hidden=64, layers=3)
    with torch.no_grad():  # weights of a trained scale: outputs of order 1, varied log-variances
        for layer in model.trunk.linear_layers:
            layer.weight.mul_(3.0)
            layer.bias.normal_(0.0, 0.3)
    return model


def test_sample_step_bf16_matches_fp32_within_bf16_error():
    model = _trained_like_ensemble()
    obs, act = torch.randn(3000, 5), torch.rand(3000, 2) * 2 - 1
    member = torch.randint(6, (3000,))
    out = {}
    for p in ("fp32", "bf16"):
        g = torch.Generator().manual_seed(3)  # the same noise for both
        out[p] = model.sample_step(obs, act, member, generator=g, precision=p)
    for ref, fast, tol in zip(out["fp32"], out["bf16"], (1e-2, 1e-2, 2e-2)):
        assert fast.dtype == torch.float32
        rel = (ref - fast).abs().mean() / ref.abs().mean()
        assert 0 < rel < tol  # close, and really computed another way
    # the fp32 path is the module's own forward (mean + std * noise of the chosen member)
    mean, logvar = model(obs, act)
    g = torch.Generator().manual_seed(3)
    noise = torch.randn(3000, 6, generator=g)
    rows = torch.arange(3000)
    sample = mean[member, rows] + (0.5 * logvar[member, rows]).exp() * noise
    torch.testing.assert_close(torch.cat(out["fp32"][:2], -1), sample, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(
        out["fp32"][2].squeeze(-1), logvar.exp().sum(-1).amax(0).sqrt(), rtol=1e-4, atol=1e-4
    )


def test_ensemble_forward_under_autocast_returns_float32():
    model = _trained_like_ensemble()
    obs, act = torch.randn(40, 5), torch.randn(40, 2)
    with autocast("bf16"):
        mean, logvar = model(obs, act)
    ref_mean, ref_logvar = model(obs, act)
    assert mean.dtype == logvar.dtype == torch.float32
    assert ((mean - ref_mean).abs().mean() / ref_mean.abs().mean()) < 2e-2
    assert (logvar <= model.max_logvar).all() and (logvar >= model.min_logvar).all()


def test_batched_critics_equal_torchrl_vmap_values_and_gradients():
    torch.manual_seed(0)
    loss = SequenceSACLoss(
        make_actor(4, 2, context_dim=None, hidden=(16, 16)),
        make_critic(4, 2, context_dim=None, hidden=(16, 16)),
        action_dim=2,
        precision="fp32",
    )
    sac = loss.sac
    assert isinstance(sac._vmap_qnetworkN0, BatchedQValue)
    td = TensorDict({"observation": torch.randn(7, 3, 4), "action": torch.randn(7, 3, 2)}, [7, 3])
    params = sac.qvalue_network_params
    fast = sac._vmap_qnetworkN0(td, params)["state_action_value"]
    grads_fast = torch.autograd.grad(fast.square().sum(), list(params.values(True, True)))
    sac._make_vmap()  # TorchRL's own vmapped critics
    ref = sac._vmap_qnetworkN0(td.clone(), params)["state_action_value"]
    grads_ref = torch.autograd.grad(ref.square().sum(), list(params.values(True, True)))
    assert fast.shape == ref.shape == (2, 7, 3, 1)
    assert not torch.allclose(fast[0], fast[1])  # two different critics
    torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-6)
    for a, b in zip(grads_fast, grads_ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_batched_critics_refuse_other_networks():
    class Odd(nn.Module):
        module = nn.LSTM(3, 3)
        out_keys = ["state_action_value"]

    assert not supports_batched(Odd())
    with pytest.raises(TypeError, match="BatchedQValue needs"):
        BatchedQValue(Odd())


def test_sequence_sac_bf16_losses_match_fp32_and_train_the_fp32_weights():
    from test_sequence_sac import _loss, _segments  # tests/ is on sys.path (rootdir import)

    steps = _segments(lengths=[5, 3, 1, 4, 2, 5])
    out = {}
    for p in ("fp32", "bf16"):
        loss = _loss()
        loss.precision = p
        torch.manual_seed(3)
        out[p] = loss(steps)
        total = out[p]["loss_actor"] + out[p]["loss_qvalue"] + out[p]["loss_alpha"]
        total.backward()
        params = [q for g in loss.parameter_groups().values() for q in g]
        assert all(q.dtype == torch.float32 for q in params)  # master weights stay float32
        assert all(q.grad is not None and torch.isfinite(q.grad).all() for q in params)
    for key in ("loss_actor", "loss_qvalue", "loss_alpha"):
        ref, fast = out["fp32"][key], out["bf16"][key]
        assert fast.dtype == torch.float32
        assert abs(fast - ref) <= 2e-2 * abs(ref) + 1e-3, key


def test_world_model_bf16_learns_like_fp32():
    from torchrl_maple.data import collect_dataset
    from torchrl_maple.world_model.training import train_world_model

    data = collect_dataset("Pendulum-v1", 1200, seed=0, progress=False)
    mse = {}
    for p in ("fp32", "bf16"):
        kw = dict(num_members=3, hidden=32, layers=2, max_epochs=8, progress=False, seed=0)
        model, report = train_world_model(data, precision=p, **kw)
        assert all(
            t.dtype == torch.float32 for t in model.state_dict().values() if t.is_floating_point()
        )
        mse[p] = report["holdout_mse_elites"]
    assert mse["bf16"] < 1.2 * mse["fp32"] + 1e-3, mse
    with pytest.raises(ValueError, match="precision"):
        train_world_model(data, precision="half", progress=False)
