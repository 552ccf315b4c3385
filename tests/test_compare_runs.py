"""bench/compare_runs.py: per-label scores against a hand computation, one figure, and a clear
error for a folder without a summary."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("compare_runs", ROOT / "bench" / "compare_runs.py")
compare_runs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(compare_runs)


def _run(folder: Path, scores: list[float]) -> Path:
    curve = [{"updates": 1000 * (i + 1), "normalized_score": s} for i, s in enumerate(scores)]
    summary = {
        "curve": curve,
        "best_normalized_score": max(scores),
        "seed": 0,
        "config": {"dataset": {"path": "/home/someone/data/hopper-medium-v5.hdf5"}},
    }
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_scores_figure_and_ledger(tmp_path):
    a = _run(tmp_path / "a", [0.0, 10.0, 20.0, 30.0, 40.0, 50.0])  # last5 mean 30
    b = _run(tmp_path / "b", [0.0, 0.0, 0.0, 0.0, 0.0, 10.0])  # last5 mean 2
    c = _run(tmp_path / "c", [5.0, 5.0])
    out = compare_runs.main(
        [f"x={a},{b}", f"y={c}", "--out", str(tmp_path / "f.png"), "--ledger", str(tmp_path / "L")]
    )
    assert out["x"]["last"] == [50.0, 10.0] and out["x"]["mean_last"] == 30.0
    assert out["x"]["last5_mean"] == [30.0, 2.0] and out["x"]["mean_last5"] == 16.0
    assert out["x"]["mean_best"] == 30.0 and out["y"]["runs"] == 1
    assert (tmp_path / "f.png").stat().st_size > 0
    kept = json.loads((tmp_path / "L" / "x" / "b" / "summary.json").read_text())
    assert kept["config"]["dataset"]["path"] == "ROOT/data/hopper-medium-v5.hdf5"
    assert kept["curve"][-1]["normalized_score"] == 10.0


def test_a_folder_without_summary_is_refused(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit) as err:
        compare_runs.main([f"x={tmp_path / 'empty'}", "--out", str(tmp_path / "f.png")])
    assert err.value.code == 2
    assert "no summary.json" in capsys.readouterr().err
