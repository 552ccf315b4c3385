"""The deployment API checks its arguments: the package's error naming the argument, never a
raw TypeError; ``act()`` refuses bad observations and leaves the policy's state untouched."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from torchrl_maple import export_policy, load_policy
from torchrl_maple.data import collect_dataset, read_d4rl
from torchrl_maple.deploy.export import load_exported_policy
from torchrl_maple.deploy.policy import DeployedPolicy, build_policy_modules
from torchrl_maple.deploy.spec import PolicySpec
from torchrl_maple.envs import make_model_env
from torchrl_maple.envs.factory import MAX_BATCH_SIZE
from torchrl_maple.errors import (
    ArgumentTypeError,
    CheckpointError,
    ConfigError,
    MapleError,
    ObservationError,
    ResultsError,
)
from torchrl_maple.world_model.gaussian import GaussianEnsemble


def _policy(recurrent: bool = True, seed: int = 0) -> DeployedPolicy:
    spec = PolicySpec(
        algo="maple" if recurrent else "mopo",
        observation_dim=3,
        action_dim=1,
        actor_hidden=[8, 8],
        action_low=[-2.0],
        action_high=[2.0],
        context_dim=4 if recurrent else None,
        hidden_size=8 if recurrent else None,
        env_id="Pendulum-v1",
    )
    torch.manual_seed(seed)
    extractor, actor = build_policy_modules(spec)
    return DeployedPolicy(actor, extractor, spec)


@pytest.mark.parametrize("path", [None, 5, 2.5, ["a"], b"run", ""])
def test_load_policy_refuses_a_non_path(path):
    with pytest.raises(ConfigError, match="path=") as err:
        load_policy(path)
    assert "str or os.PathLike" in str(err.value)


def test_load_policy_missing_path_and_bad_env_id(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_policy(tmp_path / "nope")
    with pytest.raises(ConfigError, match="env_id=3"):
        load_policy(tmp_path, env_id=3)


@pytest.mark.parametrize(
    "text, problem",
    [("{not json", "not a readable JSON"), ("[1, 2]", "not an object"), ("NaN", "not a")],
)
def test_a_malformed_summary_is_named(tmp_path, text, problem):
    (tmp_path / "checkpoint.pt").write_bytes(b"whatever")
    (tmp_path / "summary.json").write_text(text)
    with pytest.raises(ResultsError, match=problem) as err:
        load_policy(tmp_path)
    assert "summary.json" in str(err.value) and "Fix:" in str(err.value)


def _observations(n: int = 12, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 3)).astype(np.float32)


BAD = {
    "nan": np.array([0.0, np.nan, 1.0]),
    "inf": np.array([0.0, np.inf, 1.0]),
    "past float32": np.array([0.0, 1e39, 1.0]),
    "-inf in a batch": np.array([[0.0, 1.0, -np.inf]]),
    "empty": np.zeros((0, 3)),
    "wrong dim": np.zeros(4),
    "3-d": np.zeros((1, 1, 3)),
    "scalar": np.float32(1.0),
    "string": "0 1 2",
    "strings": np.array(["a", "b", "c"]),
    "ragged": [[0.0, 1.0, 2.0], [0.0, 1.0]],
    "object": np.array([None, 1.0, 2.0], dtype=object),
    "none": None,
    "dict": {"obs": [0.0, 1.0, 2.0]},
}


@pytest.mark.parametrize("name", sorted(BAD))
@pytest.mark.parametrize("recurrent", [True, False])
def test_act_refuses_bad_observations_and_keeps_its_state(name, recurrent):
    """Sequence A versus A with a bad call inserted: the same actions."""
    obs = _observations()
    policy = _policy(recurrent)
    policy.reset()
    clean = [policy.act(o) for o in obs]
    policy.reset()
    noisy = []
    for i, o in enumerate(obs):
        if i == 5:
            with pytest.raises(ObservationError, match=r"observation=.*\[3\] or \[N, 3\]"):
                policy.act(BAD[name])
        noisy.append(policy.act(o))
    np.testing.assert_array_equal(np.stack(noisy), np.stack(clean))
    assert np.isfinite(np.stack(noisy)).all()


def test_observation_error_is_a_config_and_value_error():
    policy = _policy()
    with pytest.raises(ValueError):
        policy.act([np.nan, 0.0, 0.0])
    assert issubclass(ObservationError, ConfigError) and issubclass(ObservationError, MapleError)


def test_act_supports_a_batch_of_the_same_size():
    obs = _observations(8).reshape(4, 2, 3)  # 4 steps of 2 episodes side by side
    policy = _policy()
    policy.reset()
    batched = np.stack([policy.act(step) for step in obs])
    assert batched.shape == (4, 2, 1)
    for j in range(2):  # each row is its own episode
        single = _policy()
        single.reset()
        alone = np.stack([single.act(step[j]) for step in obs])
        np.testing.assert_allclose(batched[:, j], alone, atol=1e-6)
    with pytest.raises(ObservationError, match="3 observations after 2 without reset"):
        policy.act(np.zeros((3, 3)))
    with pytest.raises(ObservationError, match="after 2"):
        policy.act(np.zeros(3))  # one observation is a batch of 1
    policy.reset()
    assert policy.act(np.zeros((3, 3))).shape == (3, 1)
    assert policy.act(torch.zeros(3, 3)).shape == (3, 1)  # tensors too


def test_act_refuses_a_non_bool_deterministic():
    with pytest.raises(ConfigError, match="deterministic='yes'"):
        _policy().act(np.zeros(3), deterministic="yes")


@pytest.mark.parametrize("out", [None, 5, b"x.pt", ""])
def test_export_refuses_a_non_path(out):
    with pytest.raises(ConfigError, match="out="):
        export_policy(_policy(), out)


def test_export_output_checks(tmp_path):
    policy = _policy()
    with pytest.raises(ConfigError, match="is a directory"):
        export_policy(policy, tmp_path)
    target = tmp_path / "p.pt"
    target.write_text("keep me")
    with pytest.raises(ConfigError, match="exists"):
        export_policy(policy, target)
    assert target.read_text() == "keep me"  # refused before anything was written
    with pytest.raises(ConfigError, match="format='onnx'"):
        export_policy(policy, tmp_path / "q.pt", format="onnx")
    with pytest.raises(ConfigError, match="overwrite=1"):
        export_policy(policy, tmp_path / "q.pt", overwrite=1)
    out = export_policy(policy, target, overwrite=True)
    step = load_exported_policy(out)
    with torch.no_grad():
        action, _ = step(torch.zeros(1, 3), torch.zeros(1, 1), torch.zeros(1, 1, 8))
    policy.reset()
    np.testing.assert_allclose(action[0].numpy(), policy.act(np.zeros(3)), atol=1e-5)
    leftovers = [name for name in os.listdir(tmp_path) if ".tmp" in name]
    assert leftovers == []  # atomic: temporary files renamed into place
    os.mkdir(tmp_path / "r.pt.json")  # a folder where the description goes
    with pytest.raises(ConfigError, match="is a directory"):
        export_policy(policy, tmp_path / "r.pt")
    assert not (tmp_path / "r.pt").exists()


def test_export_refuses_a_bad_source_path(tmp_path):
    with pytest.raises(ConfigError, match="path=None"):
        export_policy(None, tmp_path / "p.pt")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"path": None}, "path=None"),
        ({"path": 7}, "path=7"),
        ({"env_id": 3}, "env_id=3"),
        ({"env_id": ""}, "env_id=''"),
    ],
)
def test_read_d4rl_argument_types(tmp_path, kwargs, match):
    args = {"path": tmp_path / "x.hdf5", "env_id": None, **kwargs}
    with pytest.raises(ArgumentTypeError, match=match):
        read_d4rl(args.pop("path"), **args)


@pytest.fixture(scope="module")
def pendulum():
    ds = collect_dataset("Pendulum-v1", 60, seed=0, progress=False)
    model = GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=8, layers=1, stats=ds.stats)
    return model, ds


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"world_model": None}, ArgumentTypeError, "world_model='NoneType'"),
        ({"dataset": {"obs": 1}}, ArgumentTypeError, "dataset='dict'"),
        ({"batch_size": 1e9}, ArgumentTypeError, "batch_size=1000000000.0"),
        ({"batch_size": "8"}, ArgumentTypeError, "batch_size='8'"),
        ({"batch_size": True}, ArgumentTypeError, "batch_size=True"),
        ({"batch_size": 0}, ConfigError, r"batch_size=0: must be in \[1, "),
        ({"batch_size": MAX_BATCH_SIZE + 1}, ConfigError, "batch_size=2000001"),
        ({"recurrent_states": {"h": "big"}}, ConfigError, "recurrent_states="),
        ({"action_bounds": (1.0, -1.0)}, ConfigError, "low >= high"),
        ({"action_bounds": (0.0, float("nan"))}, ConfigError, "two finite numbers"),
    ],
)
def test_make_model_env_argument_checks(pendulum, kwargs, error, match):
    model, ds = pendulum
    args = {"world_model": model, "dataset": ds, "batch_size": 4, "termination": "none"}
    args.update(kwargs)
    with pytest.raises(error, match=match):
        make_model_env(args.pop("world_model"), args.pop("dataset"), **args)


def test_make_model_env_accepts_good_arguments(pendulum):
    model, ds = pendulum
    env = make_model_env(model, ds, batch_size=np.int64(4), termination="none")
    assert tuple(env.batch_size) == (4,)
    assert issubclass(ArgumentTypeError, TypeError)  # older `except TypeError` still works


def test_errors_name_the_fix(tmp_path):
    with pytest.raises(MapleError) as err:
        load_policy(Path(tmp_path) / "missing")
    assert "run directory" in str(err.value)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"episodes": 0}, "episodes=0"),
        ({"episodes": 2.5}, "episodes=2.5"),
        ({"episodes": 10**6}, r"episodes=1000000: must be an integer in \[1, 1000\]"),
        ({"seed": -1}, "seed=-1"),
        ({"max_steps": 0}, "max_steps=0"),
        ({"deterministic": "no"}, "deterministic='no'"),
        ({"env_id": 5}, "env_id=5"),
    ],
)
def test_evaluate_deployed_checks_arguments_before_any_env(kwargs, match):
    from torchrl_maple.deploy.evaluate import evaluate_deployed

    with pytest.raises(ConfigError, match=match):
        evaluate_deployed(_policy(), **kwargs)


def test_evaluate_deployed_refuses_a_non_policy():
    from torchrl_maple.deploy.evaluate import evaluate_deployed

    with pytest.raises(ArgumentTypeError, match="policy='str'"):
        evaluate_deployed("outputs/run")


def test_hidden_state_rollouts_check_their_arguments():
    from torchrl_maple.deploy.hidden_states import rollout_contexts

    model = GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=8, layers=1)
    for kwargs, match in (
        ({"members": [5]}, r"members=\[5\]"),
        ({"members": [0], "horizon": 0}, "horizon=0"),
    ):
        with pytest.raises(ConfigError, match=match):
            rollout_contexts(_policy(), model, None, **kwargs)
    with pytest.raises(ConfigError, match="no context extractor"):
        rollout_contexts(_policy(recurrent=False), model, None, [0])


ROOT = Path(__file__).resolve().parents[1]


def _recipe(name: str, *overrides: str):
    import subprocess
    import sys

    cmd = [sys.executable, str(ROOT / "recipes" / name), *overrides]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)


@pytest.mark.slow  # five recipe processes
def test_evaluate_recipe_checks_outputs_before_any_evaluation(tmp_path):
    """The checks come before any policy is loaded: the run's checkpoint here is not one."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "checkpoint.pt").write_bytes(b"not loaded")
    existing = tmp_path / "result.json"
    existing.write_text("{}")
    table = tmp_path / "t5"
    table.mkdir()
    (table / "table5.json").write_text("{}")
    (table / "hidden_states.json").write_text("{}")
    cases = [
        (("evaluate.py", f"run_dir={run}", f"out={existing}"), f"out='{existing}': exists"),
        (("evaluate.py", f"run_dir={run}", f"out={tmp_path}"), "is a directory"),
        (("evaluate.py", "suite=table5", f"runs=[{run}]", f"out={existing}"), "is a file"),
        (("evaluate.py", "suite=table5", f"runs=[{run}]", f"out={table}"), "table5.json'"),
        (("hidden_states.py", f"run_dir={run}", f"out={table}"), "hidden_states.json'"),
    ]
    for overrides, match in cases:
        proc = _recipe(*overrides)
        lines = [line for line in proc.stderr.splitlines() if line.strip()]
        assert proc.returncode == 2, proc.stderr[-2000:]
        assert lines[0].startswith("error:") and match in lines[0], proc.stderr[-2000:]
    assert existing.read_text() == "{}" and (table / "table5.json").read_text() == "{}"
