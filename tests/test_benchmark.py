"""The budget group, the launcher configs and the benchmark as a hydra multirun of the recipes
(datasets, ``recipes/offline.py -m``, the report and the status view)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_maple.baselines import maple_schedule, resolve_budget

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "recipes" / "config")
LAUNCHERS = {
    "basic": "hydra._internal.core_plugins.basic_launcher.BasicLauncher",
    "joblib": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher",
    "submitit_slurm": "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher",
    "ray": "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher",
}


@pytest.mark.parametrize("launcher", sorted(LAUNCHERS))
def test_every_launcher_config_composes(launcher):
    with initialize_config_dir(config_dir=CONFIG, version_base=None):
        for recipe in ("maple", "offline"):
            overrides = [f"hydra/launcher={launcher}", "budget=cpu"]
            cfg = compose(recipe, overrides, return_hydra_config=True)
            assert cfg.hydra.launcher._target_ == LAUNCHERS[launcher]
            assert cfg.budget.name == "cpu"


MODEL_BASED = ("maple", "maple200", "mopo", "mopo_loose")
MODEL_FREE = ("iql", "cql", "td3bc", "bc")


def _maple(*overrides: str):
    """recipes/maple.py's config as hydra composes it (budget_algo/<budget>/<algo>.yaml, then
    the command line), resolved, after the recipe's budget check."""
    from torchrl_maple.cli import check_budget_run

    with initialize_config_dir(config_dir=CONFIG, version_base=None):
        cfg = compose("maple", list(overrides))
    check_budget_run(cfg, list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


@pytest.mark.parametrize("budget", ["smoke", "cpu", "paper"])
def test_every_budget_resolves_for_every_algo(budget):
    with initialize_config_dir(config_dir=CONFIG, version_base=None):
        cfg = compose("offline", [f"budget={budget}"])
    b = OmegaConf.to_container(cfg.budget, resolve=True)
    for algo in MODEL_FREE:
        r = resolve_budget(b, algo)
        assert r["updates"] >= 1 and r["eval_every"] >= 1 and r["name"] == budget
    for algo in MODEL_BASED:  # hydra's composition: budget_algo/<budget>/<algo>.yaml
        cfg = _maple(f"budget={budget}", f"algo={algo}")
        t, schedule = cfg["trainer"], cfg["budget"]["schedule"]
        assert cfg["budget"]["name"] == budget and t["eval_every"] >= 1
        assert t["epochs"] * t["steps_per_epoch"] == schedule["updates"]
        s = maple_schedule(schedule["updates"], t["steps_per_epoch"], schedule["eval_every"])
        assert (s["epochs"], s["eval_every"]) == (t["epochs"], t["eval_every"])
    if budget == "paper":
        assert resolve_budget(b, "iql")["updates"] == 1_000_000
        assert _maple("budget=paper")["trainer"]["epochs"] == 1000
        assert maple_schedule(1_000_000, 1000, 1000)["epochs"] == 1000


def test_without_a_budget_every_algo_keeps_the_trainer_defaults():
    """budget=none's budget_algo files repeat trainer/default.yaml's schedule: kept equal."""
    import yaml

    default = yaml.safe_load((Path(CONFIG) / "trainer" / "default.yaml").read_text())
    keys = ("steps_per_epoch", "epochs", "eval_every", "eval_episodes")
    for algo in MODEL_BASED:
        trainer = _maple(f"algo={algo}")["trainer"]
        assert {k: trainer[k] for k in keys} == {k: default[k] for k in keys}, algo


def test_the_cpu_budget_trains_each_world_model_for_its_own_epochs():
    """Epochs, not seconds (the same work on every machine); MAPLE-200's 200-member ensemble
    its own, shorter, count; a command-line world_model.* wins."""
    epochs = {
        a: _maple("budget=cpu", f"algo={a}")["world_model"]["max_epochs"] for a in MODEL_BASED
    }
    assert epochs == {"maple": 75, "maple200": 22, "mopo": 40, "mopo_loose": 40}
    cfg = _maple("budget=cpu", "algo=maple200")
    assert cfg["world_model"]["num_members"] == 200 and cfg["trainer"]["epochs"] == 40
    assert _maple("budget=cpu", "world_model.max_epochs=3")["world_model"]["max_epochs"] == 3


def test_budget_updates_and_episodes_override_every_algo():
    with initialize_config_dir(config_dir=CONFIG, version_base=None):
        cfg = compose("offline", ["budget=cpu", "budget.updates=30000", "budget.eval_episodes=3"])
    b = OmegaConf.to_container(cfg.budget, resolve=True)
    for algo in ("iql", "bc"):
        r = resolve_budget(b, algo)
        assert r["updates"] == 30000 and r["eval_episodes"] == 3
    t = _maple("budget=cpu", "budget.updates=30000", "budget.eval_episodes=3")["trainer"]
    assert (t["epochs"], t["steps_per_epoch"], t["eval_every"], t["eval_episodes"]) == (
        30,
        1000,
        5,
        3,
    )
    assert maple_schedule(30000, 1000, 5000) == {
        "epochs": 30,
        "steps_per_epoch": 1000,
        "eval_every": 5,
    }
    with pytest.raises(ValueError, match="not a multiple"):
        maple_schedule(1500, 1000, 500)
    with pytest.raises(ValueError, match="not a multiple"):
        _maple("budget=cpu", "budget.updates=1500")


def test_maple_recipe_takes_the_budget(tmp_path):
    """``recipes/maple.py budget=smoke budget.updates=30``: 3 epochs of 10 steps."""
    from torchrl_maple.data import collect_dataset

    path = tmp_path / "hc.hdf5"
    collect_dataset("HalfCheetah-v5", 300, seed=0, path=path, progress=False)
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / "maple.py"),
        f"dataset.path={path}",
        "budget=smoke",
        "budget.updates=30",
        "progress=false",
        f"hydra.run.dir={tmp_path}/r",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["epochs"] == 3 and s["config"]["steps_per_epoch"] == 10 and s["updates"] == 30
    assert [p["updates"] for p in s["curve"]] == [10, 20, 30]
    assert s["budget"] == "smoke" and s["algo"] == "maple" and s["task"] == "halfcheetah-random"


def _datasets(data: Path) -> None:
    from torchrl_maple.data import collect_dataset

    for env_id, name in (("Hopper-v5", "hopper-random"), ("HalfCheetah-v5", "halfcheetah-random")):
        collect_dataset(env_id, 300, seed=0, path=data / f"{name}.hdf5", progress=False)


def _multirun(data: Path, root: Path) -> subprocess.CompletedProcess:
    """What recipes/benchmark.py did, as hydra's own multirun of recipes/offline.py."""
    cmd = [sys.executable, str(ROOT / "recipes" / "offline.py"), "-m"]
    cmd += ["task=hopper-random,halfcheetah-random", "algo=bc,td3bc", "seed=0,1"]
    cmd += ["budget=smoke", "budget.updates=40", f"dataset.path={data}/${{task.name}}.hdf5"]
    cmd += ["progress=false", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={root}"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)


def test_smoke_multirun_writes_summaries_report_and_status_and_skips_finished_runs(tmp_path):
    data, root = tmp_path / "data", tmp_path / "root"
    _datasets(data)
    proc = _multirun(data, root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summaries = sorted(root.glob("*/*/seed_*/summary.json"))
    assert len(summaries) == 8
    for path in summaries:
        s = json.loads(path.read_text())
        task, algo, seed = path.parts[-4], path.parts[-3], int(path.parts[-2][5:])
        assert (s["task"], s["algo"], s["seed"], s["budget"]) == (task, algo, seed, "smoke")
        assert s["updates"] == 40 and s["env_id"] in ("Hopper-v5", "HalfCheetah-v5")
    before = {p: p.stat().st_mtime_ns for p in summaries}
    again = _multirun(data, root)  # everything finished: every job skips itself
    assert again.returncode == 0, again.stderr[-3000:]
    assert (again.stdout + again.stderr).count("skipped") == 8
    assert all(p.stat().st_mtime_ns == before[p] for p in summaries)
    stray = root / "hopper-random" / "bc" / "seed_7" / "summary.json"  # damaged by hand
    stray.parent.mkdir()
    stray.write_text('{"task": "hopper-random", "algo": "bc", "last_normalized_score": NaN}')
    cmd = [sys.executable, "-m", "torchrl_maple.report", str(root), "--reps", "20"]
    report = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert report.returncode == 0, report.stderr[-3000:]  # a warning names it, it is left out
    assert "seed_7" in report.stderr
    md = (root / "report" / "results.md").read_text()
    assert "| halfcheetah-random |" in md and "| hopper-random |" in md and "td3bc" in md
    with open(root / "report" / "results.csv") as f:
        rows = {(r["task"], r["algo"]): r for r in csv.DictReader(f)}
    assert rows[("hopper-random", "bc")]["n_seeds"] == "2"  # seeds 0 and 1, not the damaged 7
    cmd = [sys.executable, "-m", "torchrl_maple.summaries", "status", str(root)]
    status = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert status.returncode == 0, status.stderr[-3000:]
    assert "8 finished, 0 stopped, 0 running, 1 invalid" in status.stdout
