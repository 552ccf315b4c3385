"""The code path on an explicit device: world model training, the model env and its rollouts,
the sequence-SAC update; on "cpu" always, on "cuda" when a GPU is present (skipped otherwise)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_maple.data import collect_dataset, make_segments
from torchrl_maple.envs import imagine, make_model_env
from torchrl_maple.objectives import make_maple_loss
from torchrl_maple.world_model.training import make_adam, train_world_model

DEVICES = [
    "cpu",
    pytest.param(
        "cuda",
        marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device here"),
    ),
]


def _small_loss(device, precision):
    small = {"hidden_size": 16, "context_dim": 4, "actor_hidden": (32, 32)}
    bounds = {"action_low": -2.0, "action_high": 2.0}
    loss = make_maple_loss(3, 1, critic_hidden=(32, 32), precision=precision, **small, **bounds)
    return loss.to(device)


def _on(td, device) -> bool:
    kind = torch.device(device).type
    return all(t.device.type == kind for t in td.values(True, True))


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
@pytest.mark.parametrize("device", DEVICES)
def test_world_model_rollout_and_update_stay_on_the_device(device, precision):
    data = collect_dataset("Pendulum-v1", 600, seed=0, progress=False)
    model, report = train_world_model(
        data,
        num_members=3,
        hidden=16,
        layers=2,
        max_epochs=2,
        progress=False,
        device=device,
        precision=precision,
    )
    assert all(p.device.type == torch.device(device).type for p in model.parameters())
    loss = _small_loss(device, precision)
    env = make_model_env(
        model,
        data,
        batch_size=64,
        recurrent_states=loss.recurrent_states,
        termination="none",
        device=device,
        precision=precision,
    )
    env.set_seed(0)
    with set_exploration_type(ExplorationType.RANDOM):
        traj = imagine(env, None, loss.policy, horizon=5)
    assert traj.shape == (64, 5) and _on(traj, device)
    assert all(t.dtype != torch.bfloat16 for t in traj.values(True, True))  # float32 out
    # one update on segments of the imagined data, on the device
    segments = make_segments(data.data, 5, loss.recurrent_states)[:16].to(device)
    steps = segments["steps"]
    for key, shape in loss.recurrent_states.items():
        steps[key] = torch.zeros(*steps.shape, *shape, device=device)
    optim = make_adam(loss.parameters(), 3e-4, device)
    before = [p.detach().clone() for p in loss.parameters()]
    out = loss(steps)
    (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
    optim.step()
    assert _on(out, device) and all(torch.isfinite(v) for v in out.values())
    moved = [not torch.equal(a, p) for a, p in zip(before, loss.parameters())]
    assert sum(moved) > len(moved) // 2  # the update trained the networks on the device


@pytest.mark.parametrize("device", DEVICES)
def test_trainer_epoch_keeps_data_states_and_pools_on_the_device(device):
    from torchrl_maple.trainers import MapleConfig, MapleTrainer
    from torchrl_maple.world_model import GaussianEnsemble

    data = collect_dataset("Pendulum-v1", 400, seed=0, progress=False)
    model = GaussianEnsemble(3, 1, num_members=3, hidden=16, layers=2, stats=data.stats)
    loss = _small_loss(device, "bf16")
    env = make_model_env(
        model.to(device),
        data,
        batch_size=50,
        recurrent_states=loss.recurrent_states,
        termination="none",
        device=device,
    )
    cfg = MapleConfig(
        horizon=4, rollout_batch_size=50, model_pool_size=200, batch_size=8,
        steps_per_epoch=3, epochs=1,
    )  # fmt: skip
    trainer = MapleTrainer(data, env, loss, cfg, progress=False)
    trainer.refresh_hidden_states()
    trainer.rollout_round()
    batch = trainer.sample_batch()
    assert _on(batch, device) and _on(trainer.data, device)
    assert all(h.device.type == torch.device(device).type for h in trainer.hidden.values())
    summary = trainer.train()
    assert summary["epochs"] == 1
