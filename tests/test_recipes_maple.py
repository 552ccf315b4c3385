"""Smoke runs of recipes/maple.py (preset=smoke) for maple, mopo and mopo_loose; resume; errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*overrides: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / "maple.py"),
        "preset=smoke",
        "progress=false",
        *overrides,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    if check and proc.returncode != 0:
        raise AssertionError(proc.stderr[-3000:])
    return proc


@pytest.mark.parametrize(("algo", "horizon"), [("maple", 10), ("mopo", 5)])
def test_smoke_run_writes_summary(halfcheetah_5k, tmp_path, algo, horizon):
    path, _ = halfcheetah_5k
    _run(f"dataset.path={path}", f"algo={algo}", f"hydra.run.dir={tmp_path}")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["algo"] == algo and summary["env_id"] == "HalfCheetah-v5"
    assert summary["epochs"] == 2 and summary["config"]["horizon"] == horizon  # MOPO: per task
    for key in ("last_return", "best_return", "last_normalized_score", "best_normalized_score"):
        assert isinstance(summary[key], float)
    for phase in ("model_rollouts", "sac_updates", "evaluation", "world_model"):
        assert summary["seconds"][phase] > 0
    assert (tmp_path / "world_model.pt").exists()
    assert (tmp_path / "checkpoints" / "checkpoint.pt").exists()
    assert any(p.suffix == ".csv" for p in (tmp_path / "logs").rglob("*"))


def test_resume_continues_a_run(halfcheetah_5k, tmp_path):
    path, _ = halfcheetah_5k
    common = [f"dataset.path={path}", f"hydra.run.dir={tmp_path}", "algo=mopo_loose"]
    _run(*common, "trainer.epochs=1")
    first = json.loads((tmp_path / "summary.json").read_text())
    assert first["epochs"] == 1
    _run(*common, "trainer.epochs=2", "resume=true")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["epochs"] == 2  # the command line wins over the preset
    assert [c["epoch"] for c in summary["curve"]] == [1, 2]
    assert summary["world_model"]["path"].endswith("world_model.pt")  # reused, not retrained


def test_bad_inputs_fail_clearly(tmp_path):
    proc = _run(
        f"dataset.path={tmp_path / 'missing.hdf5'}",
        "dataset.generate_env=null",
        f"hydra.run.dir={tmp_path}",
        check=False,
    )
    assert proc.returncode != 0 and "missing.hdf5" in proc.stderr
    proc = _run("preset=nope", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode != 0 and "unknown preset" in proc.stderr
