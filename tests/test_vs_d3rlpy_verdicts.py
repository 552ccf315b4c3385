"""bench/vs_d3rlpy.py's verdicts against a hand computation: ours is "within d3rlpy's seed
spread or above" when our seeds' mean reaches d3rlpy's lowest seed; --resume keeps only runs of
the same update count."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("vs_d3rlpy", ROOT / "bench" / "vs_d3rlpy.py")
vs_d3rlpy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(vs_d3rlpy)


def _run(algo, lib, seed, scores, updates=20):
    curve = [(5 * (i + 1), s) for i, s in enumerate(scores)]
    return {"algo": algo, "lib": lib, "seed": seed, "curve": curve, "updates": updates}


RESULTS = [
    _run("iql", "ours", 0, [40.0, 50.0]),
    _run("iql", "ours", 1, [30.0, 40.0]),  # last: mean 45; curve means 45, 35 -> mean 40
    _run("iql", "d3rlpy", 0, [60.0, 44.0]),  # last 44, curve mean 52
    _run("iql", "d3rlpy", 1, [50.0, 60.0]),  # last 60, curve mean 55
    _run("bc", "ours", 0, [10.0, 10.0]),
    _run("bc", "d3rlpy", 0, [20.0, 30.0]),
]


def test_verdicts_match_a_hand_computation():
    v = vs_d3rlpy.verdicts(RESULTS, ["iql", "bc", "cql"])
    assert set(v) == {"iql", "bc"}  # no runs of cql: no verdict
    assert v["iql"]["last"]["ours_mean"] == 45.0
    assert v["iql"]["last"]["d3rlpy_range"] == [44.0, 60.0]
    assert v["iql"]["last"]["within_or_above"]  # 45 >= 44
    assert v["iql"]["curve_mean"]["ours_mean"] == 40.0
    assert v["iql"]["curve_mean"]["d3rlpy_range"] == [52.0, 55.0]
    assert not v["iql"]["curve_mean"]["within_or_above"]  # 40 < 52
    assert not v["bc"]["last"]["within_or_above"]
    table = vs_d3rlpy.verdict_table(v)
    assert "| iql | 45.0 (50.0, 40.0) | 52.0 (44.0, 60.0) |" in table
    assert table.splitlines()[2].endswith("| yes / no |")


def test_resume_keeps_only_runs_of_the_same_budget(tmp_path):
    path = tmp_path / "results.json"
    assert vs_d3rlpy.finished_runs(path, 20) == []
    path.write_text(json.dumps({"results": RESULTS + [_run("td3bc", "ours", 0, [1.0], 10)]}))
    kept = vs_d3rlpy.finished_runs(path, 20)
    assert len(kept) == len(RESULTS) and all(r["updates"] == 20 for r in kept)
