"""recipes/evaluate.py (one evaluation, suite=table5), recipes/hidden_states.py, algo=maple200,
on a smoke-sized MAPLE run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from torchrl_maple import load_policy
from torchrl_maple.deploy.evaluate import evaluate_deployed
from torchrl_maple.deploy.table5 import (
    PAPER_TABLE5,
    cases_for,
    merge_rows,
    read_table5,
    table5_markdown,
)
from torchrl_maple.errors import ResultsError

ROOT = Path(__file__).resolve().parents[1]


def _recipe(name: str, *overrides: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "recipes" / name), *overrides]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    if check and proc.returncode != 0:
        raise AssertionError(proc.stderr[-3000:])
    return proc


@pytest.fixture(scope="module")
def smoke_run(halfcheetah_5k, tmp_path_factory):
    path, _ = halfcheetah_5k
    run = tmp_path_factory.mktemp("smoke_maple")
    _recipe(
        "maple.py",
        "+experiment=smoke",
        "progress=false",
        f"dataset.path={path}",
        f"hydra.run.dir={run}",
    )
    return run


def test_evaluate_writes_the_result_json(smoke_run):
    _recipe(
        "evaluate.py",
        f"run_dir={smoke_run}",
        "perturb=[gravity:0.5,friction:1.5]",
        "episodes=2",
        "seed=3",
        "max_steps=100",
        "progress=false",
    )
    result = json.loads(
        (smoke_run / "eval" / "HalfCheetah-v5_gravity0.5_friction1.5.json").read_text()
    )
    for key in ("return", "return_std", "normalized_score", "episodes", "perturb", "env_id"):
        assert key in result
    assert result["perturb"] == {"gravity": 0.5, "friction": 1.5} and result["episodes"] == 2
    assert result["env_id"] == "HalfCheetah-v5" and result["lengths"] == [100, 100]
    assert result["return"] == pytest.approx(np.mean(result["returns"]))
    policy = load_policy(smoke_run)
    again = evaluate_deployed(
        policy, perturb="gravity:0.5,friction:1.5", episodes=2, seed=3, max_steps=100
    )
    assert again["returns"] == result["returns"]  # same seed -> same result
    original = evaluate_deployed(policy, episodes=2, seed=3, max_steps=100)
    assert original["returns"] != result["returns"]  # the dynamics did change


def test_evaluate_rejects_a_bad_perturbation_before_loading(tmp_path):
    proc = _recipe("evaluate.py", f"run_dir={tmp_path}", "perturb=density:0.5", check=False)
    assert proc.returncode != 0 and "unknown field 'density'" in proc.stderr
    proc = _recipe("evaluate.py", f"run_dir={tmp_path}", check=False)
    assert proc.returncode != 0 and "no policy checkpoint" in proc.stderr


def _table5(run, out: Path, *extra: str) -> list[dict]:
    """The suite on one run (1 episode of 50 steps a case) into ``out``; its rows."""
    args = [f"runs=[{run}]", "episodes=1", "max_steps=50", f"out={out}", "progress=false"]
    _recipe("evaluate.py", "suite=table5", *args, *extra)
    return json.loads((out / "table5.json").read_text())["rows"]


def test_table5_suite(smoke_run, tmp_path):
    rows = _table5(smoke_run, tmp_path)
    assert [(r["field"], r["factor"]) for r in rows] == [
        (None, None),
        ("gravity", 0.5),
        ("gravity", 1.5),
    ]
    table = (tmp_path / "table5.md").read_text()
    assert "| HalfCheetah-medium | gravity x 50% |" in table and "(D4RL data)" in table
    assert "| 30.0 | 36.0 | 39.5 | 44.0 | 21.3 |" in table  # the paper's row
    assert "| **average** | six cases | - | 47.8 | 17.4 |" in table
    assert len(cases_for("Walker2d-v5")) == 2 and cases_for("Pendulum-v1") == []
    assert len(PAPER_TABLE5) == 6


def _row(run_dir, family, field, factor, label, score, episodes=1):
    return dict(
        run_dir=str(run_dir),
        algo=label.lower(),
        label=label,
        dataset="d",
        epoch=1,
        family=family,
        field=field,
        factor=factor,
        normalized_score=score,
        episodes=episodes,
    )


def test_table5_suite_merges_an_earlier_table(smoke_run, tmp_path):
    """merge=: the rows of runs that are gone stay; a run evaluated again replaces its rows."""
    gone = [_row("/gone/walker2d/cql", "walker2d", "mass", 0.5, "CQL", 12.3)]
    stale = [_row(smoke_run, "halfcheetah", "gravity", 0.5, "MAPLE-20", 99.9)]
    old = tmp_path / "old" / "table5.json"
    old.parent.mkdir()
    old.write_text(json.dumps({"rows": gone + stale, "episodes": 1}))
    rows = _table5(smoke_run, tmp_path / "new", f"merge={old}")
    assert rows[0] == gone[0] and len(rows) == 4  # the gone run's row, then the 3 new ones
    assert all(r["normalized_score"] != 99.9 for r in rows)  # the stale row was replaced
    table = (tmp_path / "new" / "table5.md").read_text()
    assert "| Walker2d-medium | density x 50% | 12.3 | - |" in table
    assert "/gone/walker2d/cql" in table


def test_merge_rows_matches_resolved_run_dirs(tmp_path):
    kept = [_row(tmp_path / "a", "hopper", None, None, "BC", 1.0)]
    kept.append(_row(tmp_path / "b", "hopper", None, None, "BC", 2.0))
    new = [_row(f"{tmp_path}/x/../a", "hopper", None, None, "BC", 3.0)]
    assert [r["normalized_score"] for r in merge_rows(kept, new)] == [2.0, 3.0]


def test_read_table5_rejects_a_non_finite_score(tmp_path):
    path = tmp_path / "table5.json"
    path.write_text('{"rows": [' + json.dumps(_row("r", "hopper", None, None, "BC", 1.0)) + "]}")
    assert len(read_table5(path)["rows"]) == 1
    path.write_text(path.read_text().replace("1.0", "NaN"))
    with pytest.raises(ResultsError, match=r"rows\[0\] has normalized_score=nan"):
        read_table5(path)


def test_table5_markdown_averages_complete_columns():
    rows = [
        dict(
            family=f,
            field=k,
            factor=x,
            label="MAPLE-20",
            normalized_score=10.0 * i,
            run_dir="r",
            dataset="d",
        )
        for i, (f, k, x) in enumerate(PAPER_TABLE5)
    ]
    table = table5_markdown(rows)
    assert "| **average** | six cases | 25.0 | 47.8 |" in table


def test_hidden_states_recipe(smoke_run, tmp_path):
    _recipe("hidden_states.py", f"run_dir={smoke_run}", f"out={tmp_path}", "num_states=300")
    stats = json.loads((tmp_path / "hidden_states.json").read_text())
    assert (tmp_path / "hidden_states_y.png").stat().st_size > 0
    assert (tmp_path / "hidden_states_pca.png").stat().st_size > 0
    y = np.array(stats["y_mean"])
    assert y.shape == (10, 3)  # 10 steps x the smoke run's 3 members
    np.testing.assert_allclose(y[0], y[0, 0], atol=1e-6)  # step 1: same input in every member
    assert stats["separation"][0] == pytest.approx(0.0, abs=1e-6)
    assert stats["separation"][-1] > stats["separation"][0]
    assert sorted(stats["pca"]) == ["1", "10", "5"]
    assert np.array(stats["pca"]["5"]["coords"]).shape == (3, 300, 2)
    assert np.all((y > 0) & (y <= 1))  # z = tanh(.) per dim


def test_maple200_config():
    proc = _recipe("maple.py", "algo=maple200", "--cfg", "job")
    assert "num_members: 200" in proc.stdout and "name: maple200" in proc.stdout
    assert "num_elites: null" in proc.stdout  # int(200 / 7 * 5) = 142, the paper's elites


@pytest.mark.slow
def test_maple200_runs_through_the_recipe(halfcheetah_5k, tmp_path):
    path, _ = halfcheetah_5k
    _recipe(
        "maple.py",
        "+experiment=smoke",
        "algo=maple200",
        "progress=false",
        "trainer.epochs=1",
        f"dataset.path={path}",
        f"hydra.run.dir={tmp_path}",
    )
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["algo"] == "maple200" and summary["config"]["horizon"] == 20
    assert load_policy(tmp_path).spec.algo == "maple200"


def test_env_id_from_the_dataset_metadata(halfcheetah_5k, tmp_path):
    from torchrl_maple.deploy.spec import dataset_env_id

    path, _ = halfcheetah_5k
    assert dataset_env_id(path) == "HalfCheetah-v5"
    assert dataset_env_id(tmp_path / "missing.hdf5") is None
