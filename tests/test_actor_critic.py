"""Adaptable actor, critics, and the context extractor's recurrent/single-step agreement."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from torchrl_maple.modules.actor_critic import make_actor, make_critic
from torchrl_maple.modules.context import ContextExtractor
from torchrl_maple.objectives.sequence_sac import sequence_contexts

DO, DA = 5, 2


def _step_contexts(phi, obs, prev, h0, is_init):
    """Single-step rollout of ``phi`` over [B, T], carrying the hidden state step to step."""
    hidden, out = h0, []
    for t in range(obs.shape[1]):
        td = TensorDict(
            {
                "observation": obs[:, t],
                "prev_action": prev[:, t],
                phi.hidden_key: hidden,
                "is_init": is_init[:, t],
            },
            [obs.shape[0]],
        )
        phi(td)
        out.append(td[phi.context_key])
        hidden = td["next", phi.hidden_key]
    return torch.stack(out, 1), hidden


def test_actor_bounds_and_log_std_range():
    actor = make_actor(DO, DA, context_dim=4, action_low=-2.0, action_high=2.0)
    td = TensorDict({"context": torch.randn(64, 4), "observation": 1e3 * torch.randn(64, DO)}, [64])
    with set_exploration_type(ExplorationType.RANDOM):
        actor(td)
    assert td["action"].abs().max() <= 2.0
    assert td["scale"].min() >= torch.exp(torch.tensor(-5.0)) * 0.999
    assert td["scale"].max() <= torch.exp(torch.tensor(2.0)) * 1.001
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        det = actor(td.select("context", "observation"))["action"]
    torch.testing.assert_close(det, 2.0 * torch.tanh(td["loc"]))


def test_actor_reads_context_and_mopo_actor_does_not():
    actor = make_actor(DO, DA, context_dim=4)
    obs = torch.randn(8, DO)
    a1 = actor(TensorDict({"context": torch.zeros(8, 4), "observation": obs}, [8]))["loc"]
    a2 = actor(TensorDict({"context": torch.ones(8, 4), "observation": obs}, [8]))["loc"]
    assert not torch.allclose(a1, a2)
    plain = make_actor(DO, DA, context_dim=None)
    assert list(plain.in_keys) == ["observation"]
    assert plain(TensorDict({"observation": obs}, [8]))["action"].shape == (8, DA)


def test_critic_keys_and_shape():
    q = make_critic(DO, DA, context_dim=4)
    assert list(q.in_keys) == ["value_context", "observation", "action"]
    td = TensorDict(
        {
            "value_context": torch.zeros(3, 7, 4),
            "observation": torch.zeros(3, 7, DO),
            "action": torch.zeros(3, 7, DA),
        },
        [3, 7],
    )
    assert q(td)["state_action_value"].shape == (3, 7, 1)
    assert list(make_critic(DO, DA, context_dim=None).in_keys) == ["observation", "action"]


@pytest.mark.parametrize("bad", [0, -1, 2.5])
def test_bad_dims_raise(bad):
    with pytest.raises(ValueError, match="observation_dim"):
        make_actor(bad, DA)
    with pytest.raises(ValueError, match="action_dim"):
        make_critic(DO, bad)


def test_single_step_equals_recurrent_from_stored_hidden():
    torch.manual_seed(0)
    phi = ContextExtractor(DO, DA, hidden_size=16, context_dim=3)
    b, t = 4, 6
    obs, act = torch.randn(b, t + 1, DO), torch.randn(b, t + 1, DA)
    prev = torch.cat([torch.zeros(b, 1, DA), act[:, :-1]], 1)
    h0 = torch.randn(b, 1, 16)  # a stored, non-zero start state
    no_init = torch.zeros(b, t + 1, 1, dtype=torch.bool)
    ref, _ = _step_contexts(phi, obs, prev, h0, no_init)
    steps = TensorDict(
        {
            "observation": obs[:, :t],
            "prev_action": prev[:, :t],
            "action": act[:, :t],
            ("next", "observation"): obs[:, 1:],
            "valid": torch.ones(b, t, dtype=torch.bool),
            "policy_hidden": h0.unsqueeze(1).expand(b, t, 1, 16),
        },
        [b, t],
    )
    z, z_next = sequence_contexts(phi, steps)
    torch.testing.assert_close(z, ref[:, :t])
    torch.testing.assert_close(z_next, ref[:, 1:])  # shift by one, plus one more GRU step


def test_is_init_mid_sequence_resets():
    torch.manual_seed(1)
    phi = ContextExtractor(DO, DA, hidden_size=16, context_dim=3)
    b, t, cut = 3, 7, 3
    obs, prev = torch.randn(b, t, DO), torch.randn(b, t, DA)
    h0 = torch.randn(b, 1, 16)
    is_init = torch.zeros(b, t, 1, dtype=torch.bool)
    is_init[:, cut] = True
    ref, _ = _step_contexts(phi, obs, prev, h0, is_init)
    # recurrent mode: the stored state is read at each reset, so it is zero there
    hidden = h0.unsqueeze(1).expand(b, t, 1, 16).clone()
    hidden[:, cut] = 0.0
    td = TensorDict(
        {"observation": obs, "prev_action": prev, "policy_hidden": hidden, "is_init": is_init},
        [b, t],
    )
    with set_recurrent_mode(True):
        z = phi(td)["context"]
    torch.testing.assert_close(z, ref)
    # after the reset the contexts equal a fresh rollout of the second part from zero
    fresh, _ = _step_contexts(
        phi, obs[:, cut:], prev[:, cut:], torch.zeros(b, 1, 16), is_init[:, cut:]
    )
    torch.testing.assert_close(ref[:, cut:], fresh)
    no_reset, _ = _step_contexts(phi, obs, prev, h0, torch.zeros_like(is_init))
    assert not torch.allclose(no_reset[:, cut:], ref[:, cut:])
