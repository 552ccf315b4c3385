"""bench/vs_d3rlpy.py: two processes sharing --out (one per library) see each other's finished
runs; the one that ends last writes the table and verdict of both; a finished run is skipped
under --resume, whichever process finished it."""

import importlib.util
import json
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("vs_d3rlpy_shared", ROOT / "bench" / "vs_d3rlpy.py")
vs_d3rlpy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(vs_d3rlpy)

SCORES = {"ours": [40.0, 50.0], "d3rlpy": [30.0, 45.0]}


@pytest.fixture
def fake_runs(monkeypatch):
    """Each library's run returns a fixed curve at once (training is tested elsewhere)."""
    calls = []

    def runner(lib):
        def run(ds, algo, seed, args):
            calls.append((lib, algo, seed))
            curve = [(10 * (i + 1), s + seed) for i, s in enumerate(SCORES[lib])]
            return {"curve": curve, "cpu_seconds": 1.0}

        return run

    monkeypatch.setattr(vs_d3rlpy, "run_ours", runner("ours"))
    monkeypatch.setattr(vs_d3rlpy, "run_d3rlpy", runner("d3rlpy"))
    # d3rlpy is an optional bench dependency: the install check only needs it importable
    monkeypatch.setitem(sys.modules, "d3rlpy", types.ModuleType("d3rlpy"))
    return calls


def _argv(path, out, lib, seeds="0,1"):
    return [
        "--dataset", str(path), "--algos", "bc", "--libs", lib, "--seeds", seeds,
        "--updates", "20", "--eval-every", "10", "--episodes", "1", "--out", str(out), "--resume",
    ]  # fmt: skip


def test_two_processes_sharing_out_give_one_table(halfcheetah_5k, tmp_path, fake_runs, capsys):
    path, _ = halfcheetah_5k
    out = tmp_path / "out"
    vs_d3rlpy.main(_argv(path, out, "ours"))
    report = vs_d3rlpy.main(_argv(path, out, "d3rlpy"))  # ends last: sees ours' runs
    capsys.readouterr()
    assert {(r["lib"], r["seed"]) for r in report["results"]} == {
        ("ours", 0), ("ours", 1), ("d3rlpy", 0), ("d3rlpy", 1)
    }  # fmt: skip
    table = (out / "table.md").read_text()
    # ours: last 50, 51 -> 50.5; d3rlpy's last 45, 46: 50.5 is above its range
    assert "| bc | 40.5 / 50.5 (2 seeds) | 30.5 / 45.5 (2 seeds) |" in table
    assert report["verdicts"]["bc"]["last"]["within_or_above"]
    for lib in ("ours", "d3rlpy"):
        for seed in (0, 1):
            run = json.loads((out / f"{lib}_bc_{seed}" / "result.json").read_text())
            assert run["lib"] == lib and run["seed"] == seed and run["updates"] == 20
    # a rerun of either library trains nothing: every run is finished in --out
    calls = len(fake_runs)
    vs_d3rlpy.main(_argv(path, out, "ours,d3rlpy"))
    assert len(fake_runs) == calls


def test_a_run_of_another_budget_is_not_taken_as_finished(halfcheetah_5k, tmp_path, fake_runs):
    path, _ = halfcheetah_5k
    out = tmp_path / "out"
    run = {"algo": "bc", "lib": "ours", "seed": 0, "curve": [[5, 1.0]], "updates": 5}
    (out / "ours_bc_0").mkdir(parents=True)
    (out / "ours_bc_0" / "result.json").write_text(json.dumps(run))
    vs_d3rlpy.main(_argv(path, out, "ours", seeds="0"))
    assert fake_runs == [("ours", "bc", 0)]  # 5 updates is not the 20 asked for: run again


def test_report_only_trains_nothing(halfcheetah_5k, tmp_path, fake_runs, capsys):
    path, _ = halfcheetah_5k
    out = tmp_path / "out"
    vs_d3rlpy.main(_argv(path, out, "ours", seeds="0"))  # ours seed 0 finished, d3rlpy none
    report = vs_d3rlpy.main([*_argv(path, out, "ours,d3rlpy"), "--report-only"])
    assert fake_runs == [("ours", "bc", 0)]  # the report ran nothing
    assert "| bc | 40.0 / 50.0 (1 seed) | - |" in (out / "table.md").read_text()
    assert [r["seed"] for r in report["results"]] == [0]
    with pytest.raises(SystemExit) as exc:
        vs_d3rlpy.main([*_argv(path, tmp_path / "nothing", "ours"), "--report-only"])
    assert exc.value.code == 2 and "--out=" in capsys.readouterr().err
