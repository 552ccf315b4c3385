"""bench/claims_cpu.py's measures against hand computations: the convergence rule, the
between-world share of the context's variance, the IQM and the claims' verdicts."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("claims_cpu", ROOT / "bench" / "claims_cpu.py")
claims_cpu = importlib.util.module_from_spec(spec)
spec.loader.exec_module(claims_cpu)


def _curve(scores):
    return [{"updates": 1000 * (i + 1), "normalized_score": s} for i, s in enumerate(scores)]


def test_converged_needs_the_last_three_within_the_tolerance():
    assert claims_cpu.converged(_curve([0, 30, 50, 52, 54]), 5.0) == (True, 4)
    ok, spread = claims_cpu.converged(_curve([50, 52, 58]), 5.0)
    assert not ok and spread == 8
    assert claims_cpu.converged(_curve([50, 52]), 5.0) == (False, None)


def test_between_share_matches_a_hand_computation():
    # two worlds, two episodes each, one step, 1-d context: world means -1 and +1, within +-0.5
    z = np.array([[[-1.5]], [[-0.5]], [[0.5]], [[1.5]]])
    labels = np.array([0, 0, 1, 1])
    # total variance (0 mean): (2.25 + 0.25 + 0.25 + 2.25) / 4 = 1.25; between: 1
    assert claims_cpu.between_share(z, labels) == pytest.approx([1 / 1.25])
    same = np.zeros((4, 1, 1))
    assert claims_cpu.between_share(same, labels) == pytest.approx([0.0])


def test_context_separation_tells_separated_worlds_from_mixed_ones():
    rng = np.random.default_rng(0)
    apart = {w: rng.normal(3.0 * i, 0.1, size=(20, 10, 4)) for i, w in enumerate("abc")}
    mixed = {w: rng.normal(0.0, 1.0, size=(20, 10, 4)) for w in "abc"}
    assert claims_cpu.context_separation(apart)["separates"]
    out = claims_cpu.context_separation(mixed)
    assert not out["separates"] and out["share_steps_5_50"] < out["null_p99"]


def test_iqm_is_the_mean_of_the_middle_half():
    def cell(algo, seed, score, task="Pendulum-v1"):
        return {
            "task": task,
            "dataset": "medium",
            "algo": algo,
            "seed": seed,
            "world": "original",
            "score": score,
        }

    cells = [cell("bc", s, v) for s, v in enumerate([0, 1, 2, 3, 4, 5, 6, 100])]
    cells.append(cell("bc", 0, 50.0) | {"world": "harder"})  # another world: not counted
    assert claims_cpu.world_aggregates(cells, "original")["bc"]["iqm"] == pytest.approx(3.5)
    two = [
        cell("mopo", s, v, task)
        for task, values in (("Pendulum-v1", (1.0, 2.0, 3.0)), ("Reacher-v5", (4.0, 5.0, 6.0)))
        for s, v in enumerate(values)
    ]
    agg = claims_cpu.world_aggregates(two, "original")["mopo"]
    assert agg["iqm"] == pytest.approx(3.5)  # the middle half of 1..6
    assert 1.0 <= agg["iqm_low"] <= agg["iqm"] <= agg["iqm_high"] <= 6.0


def test_verdicts():
    assert claims_cpu.verdict([True, True]) == "supported"
    assert claims_cpu.verdict([False]) == "not supported"
    assert claims_cpu.verdict([True, False]) == "mixed"
    assert claims_cpu.verdict([]) == "not tested"


def test_claims_compare_maple_with_mopo_and_the_losses_under_changed_worlds():
    cells = []
    for algo, scores in {"maple": (60, 55, 70), "mopo": (50, 20, 60), "bc": (50, 30, 80)}.items():
        for world, score in zip(("original", "harder", "easier"), scores):
            cells.append(
                {
                    "task": "Pendulum-v1",
                    "dataset": "medium",
                    "algo": algo,
                    "seed": 0,
                    "world": world,
                    "score": score,
                }
            )
    sep = [{"algo": "maple", "separates": True}]
    out = claims_cpu.claims({"cells": cells, "separation": sep})
    # (a) 60 >= 50; (b) harder: MAPLE loses 5 < 30, 20; easier: MAPLE -10 vs MOPO -10, BC -30
    assert out == {"a": "supported", "b": "mixed", "c": "supported"}


def test_converged_within_noise_matches_a_hand_computation():
    # returns -1000 .. 0 map to scores 0 .. 100: 0.1 points a unit of return
    returns = (-1000.0, -300.0, -180.0, -200.0)  # the last three: scores 70, 82, 80
    curve = [{"return": r, "normalized_score": r / 10 + 100} for r in returns]
    # episode std 300 -> SE = 0.1 * 300 / sqrt(50) = 4.2426, threshold 3.31 SE = 14.04 >= 12
    ok, spread, threshold = claims_cpu.converged_within_noise(curve, [300.0] * 4, 50, 5.0)
    assert ok and spread == pytest.approx(12.0)
    assert threshold == pytest.approx(3.31 * 4.2426, rel=1e-4)
    # narrow episodes: the threshold is the tolerance, and 12 points is a trend
    ok, _, threshold = claims_cpu.converged_within_noise(curve, [10.0] * 4, 50, 5.0)
    assert not ok and threshold == 5.0
    # 20 points exceed even the wide episodes' 14.04
    wide = curve[:3] + [{"return": -100.0, "normalized_score": 90.0}]
    assert not claims_cpu.converged_within_noise(wide, [300.0] * 4, 50, 5.0)[0]
    assert claims_cpu.converged_within_noise(curve, [None] * 4, 50, 5.0) == (False, None, None)


def test_return_stds_fall_back_to_the_loggers_csv(tmp_path):
    summary = {"curve": [{"return": 1.0, "normalized_score": 1.0}] * 2}
    csv = tmp_path / "logs" / "bc" / "scalars" / "eval" / "return_std.csv"
    csv.parent.mkdir(parents=True)
    csv.write_text("1,3.0\n2,4.5\n")
    assert claims_cpu.return_stds(tmp_path, summary) == [3.0, 4.5]
    summary["curve"] = [{"return_std": 7.0}, {"return_std": 8.0}]
    assert claims_cpu.return_stds(tmp_path, summary) == [7.0, 8.0]  # the summary's own first


def test_find_runs_keeps_the_named_task_folders_only(tmp_path):
    import shutil

    from torchrl_maple.errors import ResultsError

    ledger = ROOT / "docs" / "results" / "cpu_budget" / "ledger"
    for task in ("hopper-medium", "walker2d-medium"):
        src = ledger / task / "bc" / "seed_0" / "summary.json"
        (tmp_path / task / "bc" / "seed_0").mkdir(parents=True)
        shutil.copy(src, tmp_path / task / "bc" / "seed_0" / "summary.json")
    assert len(claims_cpu.find_runs(tmp_path)) == 2
    (only,) = claims_cpu.find_runs(tmp_path, ["walker2d-medium"])
    assert only["dir"].parents[1].name == "walker2d-medium"
    with pytest.raises(ResultsError, match=r"no runs of \['swimmer-medium'\].*hopper-medium"):
        claims_cpu.find_runs(tmp_path, ["swimmer-medium"])
