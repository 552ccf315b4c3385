"""The offline-trainer base on its own (as the baselines use it): no collector, a TorchRL loss,
evaluation in an env factory, checkpoints of its own kind, resume."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives import LossModule

from torchrl_maple.checkpoint import CheckpointError, load_checkpoint
from torchrl_maple.data import collect_dataset, make_transition_buffer
from torchrl_maple.evaluation import gym_env_factory
from torchrl_maple.trainers import Checkpointing, Evaluation, OfflineTrainer


class BCLoss(LossModule):
    """Behaviour cloning: ``||pi(s) - a||^2`` (a deterministic policy)."""

    def __init__(self, actor):
        super().__init__()
        self.actor = actor

    def forward(self, td):
        pred = self.actor(td.select("observation").clone())["action"]
        return TensorDict({"loss_bc": (pred - td["action"]).pow(2).mean()}, [])


class BCTrainer(OfflineTrainer):
    kind = "bc"


def _trainer(data, epochs, hooks=(), seed=0):
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(3, 32), nn.Tanh(), nn.Linear(32, 1))
    actor = TensorDictModule(net, in_keys=["observation"], out_keys=["action"])
    loss = BCLoss(actor)
    buffer = make_transition_buffer(data.data, 64)
    return BCTrainer(
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=1e-2),
        sample_batch=buffer.sample,
        epochs=epochs,
        steps_per_epoch=40,
        policy=actor,
        hooks=hooks,
        progress=False,
    )


def test_offline_trainer_learns_evaluates_checkpoints_and_resumes(tmp_path):
    data = collect_dataset("Pendulum-v1", 600, seed=0, progress=False)
    evaluation = Evaluation(gym_env_factory("Pendulum-v1"), episodes=1, every=2, max_steps=10)
    trainer = _trainer(data, 3, hooks=[evaluation, Checkpointing(str(tmp_path), every=1)])
    summary = trainer.train()
    losses = [m["train/loss_bc"] for m in trainer.history]
    assert summary["epochs"] == 3 and losses[-1] < losses[0]
    assert [c["epoch"] for c in summary["curve"]] == [2, 3]  # every 2 and the last
    payload = load_checkpoint(tmp_path / "checkpoint.pt", "bc")
    assert payload["epoch"] == 3 and payload["kind"] == "bc"
    with pytest.raises(CheckpointError, match="'bc' checkpoint"):
        load_checkpoint(tmp_path / "checkpoint.pt", "maple")
    resumed = _trainer(data, 5, hooks=[Checkpointing(str(tmp_path), every=1, resume=True)], seed=9)
    assert resumed.train()["epochs"] == 5
    assert [m["epoch"] for m in resumed.history] == [1, 2, 3, 4, 5]
    assert resumed.history[:3] == trainer.history
