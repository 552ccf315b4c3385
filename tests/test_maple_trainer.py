"""The MAPLE/MOPO trainer: hooks, hidden states, batches, checkpoints, resume, summary."""

from __future__ import annotations

import json
import os

import pytest
import torch
from tensordict import TensorDict

from torchrl_maple.checkpoint import CheckpointError, load_checkpoint
from torchrl_maple.data import collect_dataset
from torchrl_maple.envs import make_model_env
from torchrl_maple.evaluation import gym_env_factory
from torchrl_maple.modules import ContextExtractor
from torchrl_maple.objectives import make_maple_loss
from torchrl_maple.trainers import (
    Checkpointing,
    Evaluation,
    HiddenStateRefresh,
    LogMetrics,
    MapleConfig,
    MapleTrainer,
    load_trainer,
    offline_hidden_states,
    save_trainer,
)
from torchrl_maple.world_model import train_world_model

HID = 16


@pytest.fixture(scope="module")
def pendulum():
    dataset = collect_dataset("Pendulum-v1", 600, seed=0, progress=False)
    model, _ = train_world_model(
        dataset, num_members=3, num_elites=2, hidden=16, layers=2, max_epochs=2, progress=False
    )
    return dataset, model


def _trainer(
    pendulum,
    *,
    recurrent=True,
    hooks=(),
    seed=0,
    real_ratio=0.25,
    epochs=3,
    termination="none",
    **kw,
):
    dataset, model = pendulum
    torch.manual_seed(seed)
    loss = make_maple_loss(
        3,
        1,
        context=recurrent,
        hidden_size=HID,
        context_dim=4,
        actor_hidden=(32,),
        critic_hidden=(32,),
        action_low=-2.0,
        action_high=2.0,
    )
    env = None
    if real_ratio < 1.0:
        env = make_model_env(
            model,
            dataset,
            batch_size=40,
            recurrent_states=loss.recurrent_states,
            termination=termination,
            penalty_coef=0.25,
            penalty_clip=40.0,
        )
    config = MapleConfig(
        horizon=4,
        rollout_batch_size=40,
        model_pool_size=100,
        batch_size=8,
        real_ratio=real_ratio,
        steps_per_epoch=3,
        epochs=epochs,
        seed=seed,
    )
    return MapleTrainer(dataset, env, loss, config, hooks=hooks, progress=False, **kw)


def test_offline_hidden_states_match_a_single_step_pass(pendulum):
    dataset, _ = pendulum
    phi = ContextExtractor(3, 1, hidden_size=HID)
    hidden = offline_hidden_states(phi, dataset.data)
    data = dataset.data
    h = torch.zeros(1, 1, HID)
    for i in range(400):  # two Pendulum episodes of 200 steps
        if data["step_count"][i] == 0:
            h = torch.zeros(1, 1, HID)
        torch.testing.assert_close(hidden[i : i + 1], h, atol=1e-5, rtol=1e-5)
        td = TensorDict(
            {
                "observation": data["observation"][i : i + 1],
                "prev_action": data["prev_action"][i : i + 1],
                "policy_hidden": h,
                "is_init": torch.zeros(1, 1, dtype=torch.bool),
            },
            [1],
        )
        h = phi(td)["next", "policy_hidden"]


def test_batches_mix_real_and_model_segments(pendulum):
    trainer = _trainer(pendulum)
    assert (trainer.n_real, trainer.n_model) == (2, 6)
    trainer.refresh_hidden_states()
    rollout = trainer.rollout_round()
    assert rollout.shape == (40, 4) and len(trainer.model_pool) == 40
    batch = trainer.sample_batch()
    assert batch.shape == (8, 4)
    assert batch["policy_hidden"].shape == (8, 4, 1, HID)
    out = trainer.update(batch)
    assert torch.isfinite(out["loss_qvalue"])
    mopo = _trainer(pendulum, recurrent=False)
    n_valid = int(mopo.rollout_round()["valid"].sum()) + int(mopo.rollout_round()["valid"].sum())
    assert len(mopo.model_pool) == n_valid  # imagined steps flattened into transitions
    assert mopo.sample_batch().shape == (8, 1)


def test_trainer_is_a_torchrl_trainer_with_named_stages(pendulum, tmp_path):
    from torchrl.trainers import Trainer

    calls = []

    class Spy:
        def register(self, trainer):
            self.trainer = trainer
            trainer.register_op("post_steps_log", self.after_eval)
            trainer.register_op("checkpoint", self.at_checkpoint)

        def after_eval(self, batch):
            # after the evaluation (its metrics are there), before logging and checkpoints
            has_eval = "eval/return" in self.trainer.metrics
            calls.append(("post_steps_log", self.trainer.epoch, has_eval))
            return {"custom/answer": 42.0}

        def at_checkpoint(self):
            written = os.path.isfile(tmp_path / "checkpoint.pt")
            calls.append(("checkpoint", self.trainer.epoch, written))

    trainer = _trainer(
        pendulum,
        epochs=2,
        hooks=[
            Checkpointing(str(tmp_path), every=1),
            Evaluation(gym_env_factory("Pendulum-v1", num_envs=2), episodes=2, every=1),
            Spy(),
        ],
    )
    assert isinstance(trainer, Trainer)
    summary = trainer.train()
    assert calls == [
        ("post_steps_log", 1, True),
        ("checkpoint", 1, True),
        ("post_steps_log", 2, True),
        ("checkpoint", 2, True),
    ]
    assert [m["custom/answer"] for m in trainer.history] == [42.0, 42.0]
    assert summary["epochs"] == 2 and [c["epoch"] for c in summary["curve"]] == [1, 2]
    # each point keeps its evaluation's episode spread (the claims suite's second rule reads it)
    stds = [m["eval/return_std"] for m in trainer.history]
    assert [c["return_std"] for c in summary["curve"]] == stds and all(sd >= 0 for sd in stds)
    for key in ("last_return", "best_return", "best_epoch", "seconds"):
        assert key in summary
    # the claims suite's Pendulum references (random -1207.56, expert -184.55), by hand
    hand_score = 100 * (summary["last_return"] + 1207.56) / (-184.55 + 1207.56)
    assert summary["last_normalized_score"] == pytest.approx(hand_score)
    with pytest.raises(TypeError, match="factory"):
        Evaluation("Pendulum-v1")


def test_collector_rollouts_start_from_the_refreshed_offline_states(pendulum):
    trainer = _trainer(pendulum)
    trainer.refresh_hidden_states()
    rollout = trainer.rollout_round()
    start = rollout["observation"][:, 0]
    rows = [int((trainer.data["observation"] == o).all(-1).nonzero()[0]) for o in start]
    for key in ("policy_hidden", "value_hidden"):
        stored = trainer.hidden[key][rows]
        assert stored.abs().sum() > 0  # non-zero states (not a primer's zeros)
        torch.testing.assert_close(rollout[key][:, 0], stored)
    torch.testing.assert_close(rollout["prev_action"][:, 0], trainer.data["prev_action"][rows])


def test_same_seed_same_parameters_and_summary(pendulum):
    def run(seed):
        trainer = _trainer(pendulum, seed=seed, epochs=2, hooks=[HiddenStateRefresh(1)])
        summary = trainer.train()
        summary.pop("seconds")
        return trainer.loss.state_dict(), summary, trainer.history

    (a, sa, ha), (b, sb, hb), (c, _, _) = run(3), run(3), run(4)
    assert _same(a, b) and sa == sb and ha == hb
    assert not _same(a, c)


def test_rollout_round_before_train_uses_the_env_termination(pendulum):
    # the env alone owns termination: a rule ending every step holds before train() too
    trainer = _trainer(pendulum, termination=lambda o, a, n: torch.ones(n.shape[0], 1, dtype=bool))
    rollout = trainer.rollout_round()
    assert rollout["valid"][:, 0].all() and not rollout["valid"][:, 1:].any()
    assert len(trainer.model_pool) == 40
    penalty = rollout["next", "penalty"]
    torch.testing.assert_close(
        rollout["next", "reward"], rollout["next", "raw_reward"] - 0.25 * penalty.clamp(0, 40)
    )


def test_offline_only_and_bad_config(pendulum):
    trainer = _trainer(pendulum, real_ratio=1.0, epochs=1)
    assert trainer.n_model == 0 and trainer.train()["epochs"] == 1
    with pytest.raises(ValueError, match="model_env"):
        MapleTrainer(pendulum[0], None, trainer.loss, MapleConfig(real_ratio=0.5))
    with pytest.raises(ValueError, match="horizon"):
        MapleConfig(horizon=0)
    with pytest.raises(ValueError, match="real_ratio"):
        MapleConfig(real_ratio=1.5)


def test_checkpoint_round_trip(pendulum, tmp_path):
    trainer = _trainer(pendulum, epochs=1)
    trainer.train()
    path = save_trainer(trainer, str(tmp_path / "ck.pt"))
    assert not [p for p in os.listdir(tmp_path) if ".tmp" in p]
    payload = load_checkpoint(path, "maple")
    assert payload["format"] == "torchrl_maple.checkpoint/1" and payload["epoch"] == 1
    other = _trainer(pendulum, seed=1)
    assert not _same(other.loss.state_dict(), trainer.loss.state_dict())
    load_trainer(other, path)
    assert _same(other.loss.state_dict(), trainer.loss.state_dict())
    assert other.epoch == 1 and other.history == trainer.history
    a = trainer.optimizer.state_dict()["state"][0]["exp_avg"]
    torch.testing.assert_close(other.optimizer.state_dict()["state"][0]["exp_avg"], a)
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        load_trainer(other, str(tmp_path / "missing.pt"))
    with pytest.raises(CheckpointError, match="world_model"):
        load_checkpoint(path, "world_model")


def test_killed_run_resumes_from_its_last_checkpoint(pendulum, tmp_path):
    from torchrl.record.loggers import CSVLogger

    class Kill:
        def register(self, trainer):
            self.trainer = trainer
            trainer.register_op("checkpoint", self)  # after Checkpointing's own op

        def __call__(self):
            if self.trainer.epoch == 2:
                raise KeyboardInterrupt

    ckpt = str(tmp_path / "ckpt")
    first = _trainer(
        pendulum,
        epochs=4,
        output_dir=str(tmp_path),
        hooks=[Checkpointing(ckpt, every=1, keep_all=True), Kill()],
    )
    with pytest.raises(KeyboardInterrupt):
        first.train()
    saved = load_checkpoint(os.path.join(ckpt, "checkpoint_0002.pt"), "maple")

    seen = {}

    class Check:
        def register(self, trainer):
            self.trainer = trainer
            trainer.register_op("setup", self)  # after Checkpointing's resume

        def __call__(self):
            seen["epoch"] = self.trainer.epoch
            seen["state"] = _same(self.trainer.loss.state_dict(), saved["loss"])

    logger = CSVLogger("run", log_dir=str(tmp_path / "logs"))
    second = _trainer(
        pendulum,
        epochs=4,
        output_dir=str(tmp_path),
        hooks=[
            Checkpointing(ckpt, every=1, resume=True),
            Check(),
            HiddenStateRefresh(4),
            LogMetrics(logger),
        ],
    )
    summary = second.train()
    assert seen == {"epoch": 2, "state": True}
    assert summary["epochs"] == 4
    assert [m["epoch"] for m in second.history] == [1, 2, 3, 4]
    with open(tmp_path / "summary.json") as f:
        assert json.load(f)["epochs"] == 4
    logged = [os.path.join(d, f) for d, _, fs in os.walk(tmp_path / "logs") for f in fs]
    assert any("loss_qvalue" in p for p in logged) and any("time" in p for p in logged), logged


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_checkpoints_of_the_earlier_trainer_still_resume(pendulum, tmp_path):
    # the earlier format: its own format string and one Adam per group ("optimizers")
    trainer = _trainer(pendulum, epochs=1)
    trainer.train()
    state = trainer.checkpoint_state()
    full = state.pop("optimizer")
    per_group, offset = {}, 0
    for group in full["param_groups"]:
        n = len(group["params"])
        per_group[group["name"]] = {
            "state": {
                i: full["state"][offset + i] for i in range(n) if offset + i in full["state"]
            },
            "param_groups": [{**group, "params": list(range(n))}],
        }
        offset += n
    state.update(format="torchrl_maple.maple_checkpoint/1", optimizers=per_group)
    torch.save(state, tmp_path / "old.pt")
    other = _trainer(pendulum, seed=1)
    load_trainer(other, str(tmp_path / "old.pt"))
    assert _same(other.loss.state_dict(), trainer.loss.state_dict()) and other.epoch == 1
    mine, ref = other.optimizer.state_dict(), trainer.optimizer.state_dict()
    assert mine["state"].keys() == ref["state"].keys()
    for key, value in ref["state"].items():
        torch.testing.assert_close(mine["state"][key]["exp_avg"], value["exp_avg"])
