"""Load, act, roll out and export trained policies (issue 13)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tiny_parts import tiny_loss_and_env
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_maple import export_policy, load_policy
from torchrl_maple import keys as K
from torchrl_maple.data import collect_dataset
from torchrl_maple.deploy import PolicyLoadError
from torchrl_maple.io import load_torch_file
from torchrl_maple.trainers import Checkpointing, MapleConfig, MapleTrainer
from torchrl_maple.world_model import train_world_model

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pendulum_model():
    dataset = collect_dataset("Pendulum-v1", 400, seed=0, progress=False)
    model, _ = train_world_model(
        dataset, num_members=2, num_elites=2, hidden=16, layers=2, max_epochs=1, progress=False
    )
    return dataset, model


def _trained(pendulum_model, directory: Path, *, recurrent: bool):
    """A MAPLE (or MOPO) trainer after one short epoch, checkpointed into ``directory``."""
    dataset, model = pendulum_model
    torch.manual_seed(0)
    loss, env = tiny_loss_and_env(dataset, model, context=recurrent, penalty_coef=0.0)
    config = MapleConfig(
        horizon=3,
        rollout_batch_size=20,
        model_pool_size=40,
        batch_size=8,
        steps_per_epoch=2,
        epochs=1,
    )
    hooks = [Checkpointing(str(directory / "checkpoints"), every=1)]
    trainer = MapleTrainer(dataset, env, loss, config, hooks=hooks, progress=False)
    trainer.train()
    return trainer


@pytest.fixture(scope="module")
def maple_run(pendulum_model, tmp_path_factory):
    directory = tmp_path_factory.mktemp("maple_run")
    return _trained(pendulum_model, directory, recurrent=True), directory


def _episode_observations(policy, env_id="Pendulum-v1", steps=60, seed=3) -> np.ndarray:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    out = []
    for _ in range(steps):
        out.append(obs)
        obs, *_ = env.step(policy.act(obs))
    env.close()
    return np.stack(out).astype(np.float32)


@torch.no_grad()
def _trainer_actions(trainer, observations: np.ndarray) -> np.ndarray:
    """The trainer's own policy module, stepped by hand with its state carried."""
    hidden_key = trainer.loss.policy_context.hidden_key
    state = TensorDict(
        {
            hidden_key: torch.zeros(1, *trainer.loss.policy_context.hidden_shape),
            K.PREV_ACTION: torch.zeros(1, 1),
            K.IS_INIT: torch.ones(1, 1, dtype=torch.bool),
        },
        [1],
    )
    actions = []
    for obs in observations:
        td = state.clone(False).set(K.OBSERVATION, torch.as_tensor(obs)[None])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            trainer.policy(td)
        actions.append(td[K.ACTION][0].numpy())
        state[hidden_key] = td[K.NEXT, hidden_key]
        state[K.PREV_ACTION] = td[K.ACTION]
        state[K.IS_INIT] = torch.zeros(1, 1, dtype=torch.bool)
    return np.stack(actions)


def test_act_over_an_episode_equals_the_trainers_policy(maple_run):
    trainer, directory = maple_run
    policy = load_policy(directory, env_id="Pendulum-v1")
    assert policy.spec.context_dim == 4 and policy.spec.hidden_size == 8
    assert policy.spec.action_low == [-2.0] and policy.spec.actor_hidden == [16]
    observations = _episode_observations(policy)
    policy.reset()
    acted = np.stack([policy.act(o) for o in observations])
    np.testing.assert_allclose(acted, _trainer_actions(trainer, observations), atol=1e-6)
    assert np.abs(np.diff(acted, axis=0)).max() > 0  # the actions do depend on the history


def test_checkpoint_round_trip_gives_identical_actions(maple_run):
    _, directory = maple_run
    ckpt = directory / "checkpoints" / "checkpoint.pt"
    first, second = load_policy(ckpt, env_id="Pendulum-v1"), load_policy(ckpt, env_id="Pendulum-v1")
    observations = _episode_observations(first)
    for deterministic in (True, False):
        runs = []
        for policy in (first, second):
            policy.reset()
            torch.manual_seed(5)
            runs.append(
                np.stack([policy.act(o, deterministic=deterministic) for o in observations])
            )
        np.testing.assert_array_equal(runs[0], runs[1])
    first.reset()
    batch = first.act(np.stack([observations[0], observations[1]]))
    assert batch.shape == (2, 1) and np.all(np.abs(batch) <= 2.0)


def test_module_acts_in_a_torchrl_rollout(maple_run):
    _, directory = maple_run
    policy = load_policy(directory, env_id="Pendulum-v1")
    env = policy.make_env()
    env.set_seed(0)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(30, policy.module)
    policy.reset()
    acted = np.stack([policy.act(o) for o in rollout[K.OBSERVATION].numpy()])
    np.testing.assert_allclose(rollout[K.ACTION].numpy(), acted, atol=1e-6)
    assert rollout[K.PREV_ACTION][0].abs().sum() == 0 and rollout[K.IS_INIT][0].all()


def test_mopo_policy_loads_without_context(pendulum_model, tmp_path):
    trainer = _trained(pendulum_model, tmp_path, recurrent=False)
    policy = load_policy(tmp_path, env_id="Pendulum-v1")
    assert policy.extractor is None and policy.spec.algo == "mopo"
    obs = _episode_observations(policy, steps=5)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        expected = trainer.policy(TensorDict({K.OBSERVATION: torch.as_tensor(obs)}, [5]))
    policy.reset()
    np.testing.assert_allclose(policy.act(obs), expected[K.ACTION].numpy(), atol=1e-6)


_NO_PACKAGE = """
import json, sys
import numpy as np, torch
sys.modules["torchrl_maple"] = None   # importing it now raises ImportError
sys.modules["torchrl"] = None
path, obs_file = sys.argv[1], sys.argv[2]
step = torch.export.load(path).module() if path.endswith(".pt2") else torch.jit.load(path)
meta = json.load(open(path + ".json"))
obs = torch.as_tensor(np.load(obs_file))
action = torch.zeros(1, meta["inputs"]["prev_action"][1])
hidden = torch.zeros(1, *meta["inputs"]["hidden"][1:])
out = []
with torch.no_grad():
    for o in obs:
        action, hidden = step(o[None], action, hidden)
        out.append(action[0].numpy())
np.save(obs_file.replace("obs", "act"), np.stack(out))
"""


@pytest.mark.parametrize("name", ["policy.pt2", "policy.pt"])
def test_exported_program_matches_act_without_the_package(maple_run, tmp_path, name):
    _, directory = maple_run
    policy = load_policy(directory, env_id="Pendulum-v1")
    out = export_policy(policy, tmp_path / name)
    observations = _episode_observations(policy)
    policy.reset()
    acted = np.stack([policy.act(o) for o in observations])
    np.save(tmp_path / "obs.npy", observations)
    proc = subprocess.run(
        [sys.executable, "-c", _NO_PACKAGE, out, str(tmp_path / "obs.npy")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    np.testing.assert_allclose(np.load(tmp_path / "act.npy"), acted, atol=1e-5)
    meta = json.loads(Path(out + ".json").read_text())
    assert meta["inputs"]["hidden"] == [None, 1, 8] and meta["spec"]["env_id"] == "Pendulum-v1"


def test_bad_paths_and_shapes_fail_clearly(maple_run, pendulum_model, tmp_path):
    _, directory = maple_run
    with pytest.raises(PolicyLoadError, match="no policy checkpoint"):
        load_policy(tmp_path)
    with pytest.raises(PolicyLoadError, match="does not exist"):
        load_policy(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(PolicyLoadError, match="cannot read"):
        load_policy(tmp_path / "junk.pt")
    from torchrl_maple.world_model.file_format import save_world_model

    save_world_model(tmp_path / "wm.pt", pendulum_model[1])
    with pytest.raises(PolicyLoadError, match="world model, not a policy"):
        load_policy(tmp_path / "wm.pt")
    ckpt = directory / "checkpoints" / "checkpoint.pt"
    with pytest.raises(PolicyLoadError, match="which env"):
        load_policy(ckpt)
    with pytest.raises(PolicyLoadError, match="does not fit"):
        load_policy(ckpt, env_id="HalfCheetah-v5")  # 17-dim observations, 6-dim actions
    state = load_torch_file(ckpt)
    state["run_config"] = {
        "env_id": "Pendulum-v1",
        "algo": {"name": "maple", "context": True, "hidden_size": 32, "context_dim": 4,
                 "actor_hidden": [16]},
    }  # fmt: skip
    torch.save(state, tmp_path / "other_shape.pt")
    with pytest.raises(PolicyLoadError, match="does not fit the context extractor"):
        load_policy(tmp_path / "other_shape.pt")
    policy = load_policy(ckpt, env_id="Pendulum-v1")
    with pytest.raises(ValueError, match=r"observation must be \[3\]"):
        policy.act(np.zeros(4))
    policy.act(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="without reset"):
        policy.act(np.zeros((3, 3)))


@pytest.mark.parametrize("kind", ["iql", "td3bc"])
def test_baseline_checkpoints_load_act_and_export(kind, tmp_path):
    from torchrl_maple.baselines.losses import make_baseline
    from torchrl_maple.baselines.trainer import GroupedLoss
    from torchrl_maple.checkpoint import save_checkpoint

    torch.manual_seed(0)
    baseline = make_baseline(kind, 3, 1, action_bounds=(-2.0, 2.0), obs_mean=torch.ones(3))
    path = tmp_path / "checkpoints" / "checkpoint.pt"
    save_checkpoint(path, kind, {"loss": GroupedLoss(baseline).state_dict(), "epoch": 3})
    policy = load_policy(tmp_path, env_id="Pendulum-v1")
    assert policy.spec.algo == kind and policy.extractor is None
    obs = _episode_observations(policy, steps=20)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        expected = baseline.policy(TensorDict({K.OBSERVATION: torch.as_tensor(obs)}, [20]))
    policy.reset()
    acted = policy.act(obs)
    np.testing.assert_allclose(acted, expected[K.ACTION].numpy(), atol=1e-6)
    step = torch.jit.load(export_policy(policy, tmp_path / "p.pt"))
    with torch.no_grad():
        exported, _ = step(torch.as_tensor(obs), torch.zeros(20, 1), torch.zeros(20, 1, 0))
    np.testing.assert_allclose(exported.numpy(), acted, atol=1e-5)
    with pytest.raises(PolicyLoadError, match="does not fit"):
        load_policy(tmp_path, env_id="HalfCheetah-v5")
