"""recipes/maple.py: +experiment=smoke runs (maple, mopo, mopo_loose), the task group, resume,
what --cfg job shows, --help, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import pytest
import yaml

from torchrl_maple.precision import resolve_precision
from torchrl_maple.world_model.training import load_world_model

ROOT = Path(__file__).resolve().parents[1]
RECIPE = str(ROOT / "recipes" / "maple.py")


def _run(*overrides: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = [sys.executable, RECIPE, "+experiment=smoke", "progress=false", *overrides]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    if check and proc.returncode != 0:
        raise AssertionError(proc.stderr[-3000:])
    return proc


def _cfg_job(*overrides: str) -> dict:
    cmd = [sys.executable, RECIPE, "--cfg", "job", "--resolve", *overrides]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT, check=True)
    return yaml.safe_load(out.stdout)


def _compose(*overrides: str) -> dict:
    """The recipe's config as hydra composes it (in-process, resolved)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import torchrl_maple.cli  # noqa: F401  (registers the budgets' resolvers, as the recipe does)

    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
        return OmegaConf.to_container(compose("maple", overrides=list(overrides)), resolve=True)


@pytest.mark.parametrize(("algo", "horizon", "coef"), [("maple", 10, 0.25), ("mopo", 5, 0.5)])
def test_smoke_run_writes_summary(halfcheetah_5k, tmp_path, algo, horizon, coef):
    path, _ = halfcheetah_5k
    _run(f"dataset.path={path}", f"algo={algo}", f"hydra.run.dir={tmp_path}")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["algo"] == algo and summary["env_id"] == "HalfCheetah-v5"
    # the task comes from the file's metadata (random HalfCheetah data): MOPO's H 5, lambda 0.5
    assert summary["task"] == "halfcheetah-random"
    assert (summary["horizon"], summary["penalty_coef"]) == (horizon, coef)
    assert summary["epochs"] == 2 and summary["config"]["horizon"] == horizon
    # the precision `auto` resolved to here, beside the configured `auto`
    assert summary["precision"] == resolve_precision("auto", "cpu")
    assert summary["resolved_config"]["precision"] == "auto"
    for key in ("last_return", "best_return", "last_normalized_score", "best_normalized_score"):
        assert isinstance(summary[key], float)
    for phase in ("model_rollouts", "sac_updates", "evaluation", "world_model"):
        assert summary["seconds"][phase] > 0
    assert (tmp_path / "world_model.pt").exists()
    assert (tmp_path / "checkpoints" / "checkpoint.pt").exists()
    assert any(p.suffix == ".csv" for p in (tmp_path / "logs").rglob("*"))
    # MAPLE clips its imagined rewards and clamps its TD targets to the data's reward range
    # (hand: lambda 0.25, U <= 40, gamma 0.99), as the authors' code does; MOPO does not
    with h5py.File(path) as f:
        r = f["rewards"][:]
    low, high = (r.min() - 0.25 * 40.0) / 0.01, r.max() / 0.01
    log = (tmp_path / "maple.log").read_text()
    clamped = f"{algo}: TD targets clamped to [{low:.1f}, {high:.1f}]"
    assert (clamped in log) == (algo == "maple"), log[-2000:]
    clipped = f"{algo}: imagined rewards clipped to [{r.min() - 10.0:.2f}, {r.max():.2f}]"
    assert (clipped in log) == (algo == "maple"), log[-2000:]
    # the start-up check of the penalty on the data's own transitions (random data: r < 0, so
    # the penalty is not what makes an early end pay, and there is no warning)
    assert f"{algo}: the data's own transitions earn r - lambda*U = " in log, log[-2000:]
    assert "worth less than ending an episode" not in log


def test_cfg_job_shows_the_run(halfcheetah_5k, tmp_path):
    """--cfg job and .hydra/config.yaml show what the run used (members, epochs, sizes)."""
    path, _ = halfcheetah_5k
    shown = _cfg_job("+experiment=smoke", "algo=mopo")
    assert shown["world_model"]["num_members"] == 3 and shown["trainer"]["epochs"] == 2
    assert shown["algo"]["horizon"] == 5 and shown["algo"]["penalty_coef"] == 1.0  # no task
    _run(f"dataset.path={path}", "algo=mopo", "trainer.epochs=1", f"hydra.run.dir={tmp_path}")
    saved = yaml.safe_load((tmp_path / ".hydra" / "config.yaml").read_text())
    summary = json.loads((tmp_path / "summary.json").read_text())
    members = load_world_model(tmp_path / "world_model.pt").config()["num_members"]
    assert saved["world_model"]["num_members"] == 3 == members
    assert saved["trainer"]["epochs"] == 1 == summary["epochs"]  # the command line wins
    assert summary["resolved_config"]["algo"]["horizon"] == summary["config"]["horizon"] == 5


def test_task_group_sets_per_task_h_and_lambda():
    """The paper's App. B.3 exceptions for MAPLE and MOPO's official per-task values."""
    expected = {
        ("maple", "halfcheetah-medium-expert"): (10, 5.0),
        ("maple", "hopper-medium-replay"): (5, 1.0),
        ("maple", "walker2d-medium"): (10, 0.25),
        ("mopo_loose", "hopper-medium-replay"): (5, 1.0),
        ("mopo", "halfcheetah-medium"): (1, 1.0),
        ("mopo", "walker2d-medium-expert"): (1, 2.0),
        ("mopo", "hopper-medium"): (5, 5.0),
    }
    for (algo, task), (horizon, coef) in expected.items():
        shown = _compose(f"algo={algo}", f"task={task}")
        assert (shown["algo"]["horizon"], shown["algo"]["penalty_coef"]) == (horizon, coef)
        assert shown["task"]["env_id"].split("-")[0].lower() == task.split("-")[0]


def test_task_files_cover_every_dataset():
    tasks = sorted(p.stem for p in (ROOT / "recipes" / "config" / "task").glob("*.yaml"))
    qualities = ("expert", "medium", "medium-expert", "medium-replay", "random")
    locomotion = [f"{e}-{q}" for e in ("halfcheetah", "hopper", "walker2d") for q in qualities]
    claims_envs = ("inverteddoublependulum", "pendulum", "swimmer")
    claims = [f"{e}-{q}" for e in claims_envs for q in qualities[1::2]]
    assert tasks == sorted(locomotion + claims)  # the claims suite: medium and medium-replay
    for name in tasks:
        task = yaml.safe_load((ROOT / "recipes" / "config" / "task" / f"{name}.yaml").read_text())
        assert task["name"] == name and name.endswith(task["quality"])
        assert set(task) >= {"env_id", "maple", "maple200", "mopo"}


def test_mopo_on_a_file_of_unknown_quality_runs_with_one_warning(tmp_path):
    from torchrl_maple.data import collect_dataset

    data = tmp_path / "data.hdf5"
    collect_dataset("HalfCheetah-v5", 1500, seed=0, path=data, behavior="uniform", progress=False)
    proc = _run(f"dataset.path={data}", "algo=mopo", f"hydra.run.dir={tmp_path / 'run'}")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["task"] is None and (summary["horizon"], summary["penalty_coef"]) == (5, 1.0)
    assert proc.stderr.count("no task config") + proc.stdout.count("no task config") == 1


def test_resume_continues_a_run(halfcheetah_5k, tmp_path):
    path, _ = halfcheetah_5k
    common = [f"dataset.path={path}", f"hydra.run.dir={tmp_path}", "algo=mopo_loose"]
    _run(*common, "trainer.epochs=1")
    first = json.loads((tmp_path / "summary.json").read_text())
    assert first["epochs"] == 1
    _run(*common, "trainer.epochs=2", "resume=true")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["epochs"] == 2  # the command line wins over the experiment
    seconds = summary["seconds"]  # the run's time, both processes
    assert seconds["total"] >= seconds["training"] > first["seconds"]["training"]
    assert [c["epoch"] for c in summary["curve"]] == [1, 2]
    assert summary["world_model"]["path"].endswith("world_model.pt")  # reused, not retrained
    assert (
        summary["world_model"]["holdout_mse_elites"] == first["world_model"]["holdout_mse_elites"]
    )
    proc = _run(*common, "trainer.epochs=3", "resume=true", "trainer.lr=1e-3", check=False)
    assert proc.returncode == 2 and "trainer.lr: 0.0003 -> 0.001" in proc.stderr, proc.stderr
    assert json.loads((tmp_path / "summary.json").read_text())["epochs"] == 2  # untouched


def test_help_lists_only_this_recipes_groups():
    cmd = [sys.executable, RECIPE, "--help"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT).stdout
    groups = out.split("== Config ==")[0]
    for group in ("dataset:", "world_model:", "algo:", "trainer:", "logger:", "task:"):
        assert f"\n{group}" in groups
    assert "+experiment: smoke" in groups
    cmd[1] = str(ROOT / "recipes" / "train_world_model.py")
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT).stdout
    groups = out.split("== Config ==")[0]
    assert "\ndataset:" in groups and "\nlogger:" in groups
    assert "algo:" not in groups and "task:" not in groups and "experiment" not in groups


def test_bad_inputs_fail_clearly(halfcheetah_5k, tmp_path):
    proc = _run(
        f"dataset.path={tmp_path / 'missing.hdf5'}",
        "dataset.generate_env=null",
        f"hydra.run.dir={tmp_path}",
        check=False,
    )
    assert proc.returncode == 2 and "missing.hdf5: file not found" in proc.stderr
    proc = _run("+experiment=nope", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode != 0 and "experiment" in proc.stderr and "nope" in proc.stderr
    path, _ = halfcheetah_5k
    proc = _run(
        f"dataset.path={path}", "task=hopper-medium", f"hydra.run.dir={tmp_path}", check=False
    )
    assert proc.returncode == 2 and "task=halfcheetah-medium" in proc.stderr


def test_the_recipes_import_no_other_recipe():
    for recipe in (ROOT / "recipes").glob("*.py"):
        text = recipe.read_text()
        assert "sys.path" not in text, recipe
    assert not (ROOT / "recipes" / "utils.py").exists()


def test_library_never_imports_hydra():
    """Only torchrl_maple.cli (the recipe layer) and torchrl_maple.configs (typed configs on
    TorchRL's config system, which is hydra's) may import hydra / omegaconf."""
    package = ROOT / "torchrl_maple"
    files = sorted(package.rglob("*.py"))
    names = [".".join(f.relative_to(ROOT).with_suffix("").parts) for f in files]
    hydra_layers = ("torchrl_maple.cli", "torchrl_maple.configs")
    names = [n.removesuffix(".__init__") for n in names if not n.startswith(hydra_layers)]
    assert len(names) > 30
    code = (
        f"import importlib, sys\nfor name in {names!r}:\n    importlib.import_module(name)\n"
        "print(sorted(k for k in sys.modules if k.split('.')[0] in ('hydra', 'omegaconf')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


def test_with_task_from_metadata_file_name_or_nothing(caplog):
    from types import SimpleNamespace as Dataset

    from hydra import compose, initialize_config_dir

    from torchrl_maple.cli import with_task

    cases = [  # (metadata, file name, env id) -> task
        ({"quality": "medium-replay"}, "x.hdf5", "Hopper-v5", "hopper-medium-replay"),
        ({"behavior_policy": "random"}, "x.hdf5", "HalfCheetah-v5", "halfcheetah-random"),
        ({}, "walker2d-medium-expert-v2.hdf5", "Walker2d-v5", "walker2d-medium-expert"),
        ({}, "data.hdf5", "Hopper-v5", None),
        ({"quality": "medium"}, "x.hdf5", "Pendulum-v1", "pendulum-medium"),
        ({"quality": "medium"}, "x.hdf5", "HumanoidStandup-v5", None),
    ]
    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
        for meta, name, env_id, expected in cases:
            cfg = compose("maple", overrides=["algo=mopo"])
            caplog.clear()
            dataset = Dataset(metadata=meta, path=name)
            task, run = with_task(cfg, dataset, env_id)
            assert task == expected
            assert cfg.get("task") is None  # the composed config is left as it is
            warnings = [r for r in caplog.records if r.levelname == "WARNING"]
            assert len(warnings) == (expected is None)
            if expected == "walker2d-medium-expert":
                assert (run.algo.horizon, run.algo.penalty_coef) == (1, 2.0)  # MOPO's values
            if expected is None:
                assert run is cfg and (run.algo.horizon, run.algo.penalty_coef) == (5, 1.0)
                assert name in warnings[0].getMessage()
        cfg = compose("maple", overrides=["task=hopper-medium"])
        with pytest.raises(ValueError, match="task=halfcheetah-medium"):
            with_task(cfg, Dataset(metadata={}, path="hc.hdf5"), "HalfCheetah-v5")
        cfg = compose("maple")
    # outside a hydra context, the checkout's recipes/config is read
    dataset = Dataset(metadata={"quality": "medium-expert"}, path="x.hdf5")
    task, run = with_task(cfg, dataset, "HalfCheetah-v5")
    assert task == "halfcheetah-medium-expert"
    assert (run.algo.horizon, run.algo.penalty_coef) == (10, 5.0)  # App. B.3's exception
