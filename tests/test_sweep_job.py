"""Hydra's own multirun of the recipes: ``<root>/<task>/<algo>/seed_<seed>/``, a finished job
skips itself, a killed one resumes (``torchrl_maple.cli.sweep_job``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from torchrl_maple.cli.sweep_job import (
    finished_summary,
    has_checkpoint,
    sweep_subdir,
)

ROOT = Path(__file__).resolve().parents[1]


def _summary(run_dir: Path, **fields) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "summary.json").write_text(json.dumps(fields))


def test_sweep_subdir_names_task_algo_seed_or_the_dataset_stem():
    assert sweep_subdir("walker2d-medium", "x.hdf5", "mopo", 1) == "walker2d-medium/mopo/seed_1"
    assert sweep_subdir(None, "/d/hopper-medium-v5.hdf5", "bc", 3) == "hopper-medium-v5/bc/seed_3"
    assert sweep_subdir(None, None, "maple", 0) == "run/maple/seed_0"


@pytest.mark.parametrize(
    ("fields", "finished"),
    [
        ({"status": "finished", "algo": "bc", "seed": 0}, True),
        ({"status": "stopped", "algo": "bc", "seed": 0, "reason": "NaN"}, False),
        ({"stopped": "NaN in loss_actor", "algo": "bc", "seed": 0}, False),
        ({"algo": "bc", "seed": 0}, False),  # the trainer's summary, before the recipe's own
        ({"algo": "bc", "seed": 0, "resolved_config": {}}, True),  # a summary of before `status`
        ({"status": "finished", "algo": "iql", "seed": 0}, False),  # another run's folder
        ({"status": "finished", "algo": "bc", "seed": 1}, False),
    ],
)
def test_finished_summary(tmp_path, fields, finished):
    _summary(tmp_path, **fields)
    assert (finished_summary(tmp_path, algo="bc", seed=0) is not None) is finished


def test_a_malformed_or_missing_summary_is_not_finished(tmp_path):
    assert finished_summary(tmp_path, algo="bc", seed=0) is None
    (tmp_path / "summary.json").write_text("{not json")
    assert finished_summary(tmp_path, algo="bc", seed=0) is None
    (tmp_path / "summary.json").write_text("[1, 2]")
    assert finished_summary(tmp_path, algo="bc", seed=0) is None


def test_has_checkpoint(tmp_path):
    assert not has_checkpoint(tmp_path)
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "world_model_training.pt").write_bytes(b"x")
    assert has_checkpoint(tmp_path)


def test_the_cli_refuses_to_start_over_on_a_checkpoint(tmp_path):
    """The restart of a plain command without resume=true: one line, exit 2, nothing written."""
    (tmp_path / "checkpoints").mkdir()
    checkpoint = tmp_path / "checkpoints" / "checkpoint.pt"
    checkpoint.write_bytes(b"an earlier run's state")
    cmd = [sys.executable, str(ROOT / "recipes" / "offline.py"), "algo=bc", "dataset=smoke"]
    cmd += ["budget=smoke", "progress=false", f"hydra.run.dir={tmp_path}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "resume=true" in lines[0] and "hydra.run.dir" in lines[0]
    assert checkpoint.read_bytes() == b"an earlier run's state"
    assert not (tmp_path / "summary.json").exists()


# --------------------------------------------------------------------------- real multiruns
@pytest.fixture(scope="module")
def hopper_data(tmp_path_factory):
    from torchrl_maple.data import collect_dataset

    data = tmp_path_factory.mktemp("sweep_data")
    collect_dataset("Hopper-v5", 1500, seed=0, path=data / "hopper-random.hdf5", progress=False)
    return data


def _offline_sweep(data: Path, root: Path, *extra: str) -> list[str]:
    cmd = [sys.executable, str(ROOT / "recipes" / "offline.py"), "-m", "task=hopper-random"]
    cmd += ["algo=bc", "seed=0,1", f"dataset.path={data}/${{task.name}}.hdf5", "budget=smoke"]
    return [*cmd, "progress=false", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={root}", *extra]


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.mark.slow  # ~50 s; CI keeps test_benchmark's skip of finished runs and the kill test
def test_a_rerun_skips_finished_jobs_and_reruns_a_stopped_one(hopper_data, tmp_path):
    root = tmp_path / "root"
    _run(_offline_sweep(hopper_data, root))
    runs = [root / "hopper-random" / "bc" / f"seed_{s}" for s in (0, 1)]
    first = [json.loads((r / "summary.json").read_text()) for r in runs]
    assert [s["seed"] for s in first] == [0, 1] and all(s["status"] == "finished" for s in first)
    texts = [(r / "summary.json").read_text() for r in runs]

    again = _run(_offline_sweep(hopper_data, root))
    assert [(r / "summary.json").read_text() for r in runs] == texts  # nothing redone
    assert (again.stdout + again.stderr).count("skipped") == 2

    stopped = {**first[1], "status": "stopped", "reason": "NaN in loss_actor"}
    (runs[1] / "summary.json").write_text(json.dumps(stopped))
    _run(_offline_sweep(hopper_data, root))
    redone = json.loads((runs[1] / "summary.json").read_text())
    assert redone["status"] == "finished" and redone["updates"] == first[1]["updates"]
    assert (runs[0] / "summary.json").read_text() == texts[0]


def test_a_killed_sweep_resumes_when_the_command_is_run_again(hopper_data, tmp_path):
    root = tmp_path / "root"
    cmd = _offline_sweep(hopper_data, root, "budget.updates=6000", "seed=0")
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    run = root / "hopper-random" / "bc" / "seed_0"
    try:
        for _ in range(1200):  # up to 10 min on a loaded machine: a checkpoint, then the kill
            if (run / "checkpoints" / "checkpoint.pt").exists() or proc.poll() is not None:
                break
            time.sleep(0.5)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    if (run / "summary.json").exists():
        pytest.skip("the run finished before it could be killed")
    assert (run / "checkpoints" / "checkpoint.pt").exists()
    out = _run(cmd)
    assert "resuming from its checkpoints" in out.stdout + out.stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "finished" and summary["updates"] == 6000
    updates = [p["updates"] for p in summary["curve"]]
    assert updates == sorted(set(updates)) and updates[-1] == 6000
