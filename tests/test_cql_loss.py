"""CQL(H)'s conservative term: the reference's estimator, checked against a hand computation."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import CQLLoss

from torchrl_maple.baselines import make_baseline
from torchrl_maple.baselines.cql_loss import CQLHLoss
from torchrl_maple.baselines.hparams import check_hparams
from torchrl_maple.errors import ConfigError, MapleError

OBS, ACT, BATCH, N = 4, 2, 3, 5


def _batch(batch: int = BATCH, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    shape = (batch, 1)
    return TensorDict(
        {
            "observation": torch.randn(batch, OBS, generator=g),
            "action": torch.rand(batch, ACT, generator=g) * 4 - 2,
            ("next", "observation"): torch.randn(batch, OBS, generator=g),
            ("next", "reward"): torch.randn(shape, generator=g),
            ("next", "done"): torch.zeros(shape, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(shape, dtype=torch.bool),
        },
        [batch],
    )


def _cql(**hparams):
    hp = {"num_random": N, "hidden": [16], "actor_hidden": [16], **hparams}
    return make_baseline("cql", OBS, ACT, action_bounds=(-2.0, 2.0), hparams=hp, seed=0).loss


def _q(loss, critic: int, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    td = TensorDict({"observation": obs, "action": action}, [obs.shape[0]])
    with loss.qvalue_network_params[critic].to_module(loss.qvalue_network):
        return loss.qvalue_network(td).get("state_action_value").squeeze(-1)


def _log_prob(loss, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    with loss.actor_network_params.to_module(loss.actor_network):
        dist = loss.actor_network.get_dist(TensorDict({"observation": obs}, [obs.shape[0]]))
    return dist.log_prob(action)


def test_the_conservative_term_matches_a_hand_computation():
    """Per state s and critic c: ``logsumexp_j (Q_c(s, a_j) - log p_j) - Q_c(s, a_data)`` over
    the 3 N proposals, each at s (Kumar et al. 2020, App. F; CORL's cql.py)."""
    loss, td = _cql(), _batch()
    loss.q_loss(td)  # writes Q(s, a_data) for the conservative term
    torch.manual_seed(1)
    actions, log_density = loss.cql_proposals(td)
    term = loss.cql_term(td, actions, log_density)
    assert term.shape == (2, BATCH)
    for c in range(2):
        for i in range(BATCH):
            obs = td["observation"][i].expand(3 * N, OBS)
            q = _q(loss, c, obs, actions[i])
            data = _q(loss, c, td["observation"][i : i + 1], td["action"][i : i + 1])
            hand = math.log(sum(math.exp(v) for v in (q - log_density[i]).tolist())) - data
            assert term[c, i].item() == pytest.approx(hand.item(), rel=1e-5, abs=1e-5)


def test_the_proposals_are_uniform_and_the_policy_at_s_and_at_next_s():
    loss, td = _cql(), _batch()
    torch.manual_seed(2)
    actions, log_density = loss.cql_proposals(td)
    assert actions.shape == (BATCH, 3 * N, ACT) and log_density.shape == (BATCH, 3 * N)
    uniform = actions[:, :N]
    assert uniform.abs().max() <= 2.0 and uniform.abs().max() > 1.0  # Pendulum-like [-2, 2]
    torch.testing.assert_close(log_density[:, :N], torch.full((BATCH, N), -ACT * math.log(4.0)))
    for i in range(BATCH):
        here = _log_prob(loss, td["observation"][i].expand(N, OBS), actions[i, N : 2 * N])
        there_obs = td["next", "observation"][i].expand(N, OBS)
        there = _log_prob(loss, there_obs, actions[i, 2 * N :])
        torch.testing.assert_close(log_density[i, N : 2 * N], here, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(log_density[i, 2 * N :], there, rtol=1e-4, atol=1e-4)
    assert not log_density.requires_grad


def test_the_loss_is_the_weighted_mean_and_moves_only_the_critics():
    loss, td = _cql(min_q_weight=3.0), _batch()
    loss.q_loss(td)
    torch.manual_seed(3)
    proposals = loss.cql_proposals(td)
    torch.manual_seed(3)
    value, _ = loss.cql_loss(td)
    expected = 3.0 * loss.cql_term(td, *proposals).sum(0).mean()
    assert value.item() == pytest.approx(expected.item(), rel=1e-6)
    value.backward()
    q_grads = [p.grad for p in loss.qvalue_network_params.values(True, True) if p.requires_grad]
    assert any(g is not None and g.abs().sum() > 0 for g in q_grads)
    actor = [p for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in actor)


def test_torchrls_own_estimator_is_kept_by_name_and_differs(monkeypatch):
    """``conservative_estimator=torchrl`` is TorchRL 0.14's ``CQLLoss`` as it is, whose
    log-sum-exp runs over the 3 proposals of each sample index (a ``[B N, 3]`` tensor), not over
    the 3 N actions of each state; this pins that difference."""
    ours, theirs = _cql(), _cql(conservative_estimator="torchrl")
    assert type(ours) is CQLHLoss and type(theirs) is CQLLoss
    shapes = []
    original = torch.logsumexp

    def spy(x, dim, *args, **kwargs):
        shapes.append(tuple(x.shape))
        return original(x, dim, *args, **kwargs)

    monkeypatch.setattr(torch, "logsumexp", spy)
    theirs(_batch())
    assert shapes == [(BATCH * N, 3)] * 2
    shapes.clear()
    ours(_batch())
    assert shapes == [(2, BATCH, 3 * N)]


@pytest.mark.parametrize("value", ["cqlh", "", 3])
def test_a_bad_estimator_name_is_refused(value):
    with pytest.raises(MapleError, match="conservative_estimator.*cql_h"):
        check_hparams("cql", {"conservative_estimator": value})
    with pytest.raises(MapleError, match="conservative_estimator.*cql_h"):
        _cql(conservative_estimator=value)


def test_bad_bounds_and_batches_are_refused():
    loss = _cql()
    with pytest.raises(ConfigError, match="action_bounds.*low < high"):
        CQLHLoss(loss.actor_network, loss.qvalue_network, action_low=1.0, action_high=1.0)
    with pytest.raises(ConfigError, match="flat batch.*reshape"):
        loss.cql_proposals(_batch(4).reshape(2, 2))


@pytest.mark.parametrize("hparams", [{"with_lagrange": True}, {"max_q_backup": True}])
def test_the_variants_run_with_the_reference_term(hparams):
    """The Lagrange variant reads the per-state conservative terms ``cql_q1_loss`` and
    ``cql_q2_loss`` (``[B]`` here, as the reference's); the max-backup one changes only the
    target. Both give finite losses and gradients."""
    loss, td = _cql(**hparams), _batch()
    out = loss(td)
    assert td.get(loss.tensor_keys.cql_q1_loss).shape == (BATCH,)
    assert all(torch.isfinite(v).all() for v in out.values() if torch.is_tensor(v))
    (out["loss_qvalue"] + out["loss_cql"]).backward()
    if hparams.get("with_lagrange"):
        assert "loss_alpha_prime" in out.keys()
