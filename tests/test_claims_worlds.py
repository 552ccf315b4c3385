"""bench/claims_worlds.py: the claims suite's rule for changed worlds, on hand-made scores, and
the measurement end to end on Pendulum's shipped snapshots; bad input exits 2."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from torchrl_maple.errors import MapleError

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("claims_worlds", ROOT / "bench" / "claims_worlds.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)
SNAPS = ROOT / "torchrl_maple" / "behavior" / "snapshots" / "Pendulum-v1"
WORLDS = f"worlds Pendulum-v1 --medium {SNAPS / 'medium.pt'} --expert {SNAPS / 'expert.pt'}"


def _s(medium, expert):
    return {"medium": medium, "expert": expert}


def test_harder_is_the_smallest_qualifying_change():
    scores = {
        "original": _s(50, 100),
        "gear:0.5": _s(45, 95),  # drop 10 % < 20 %: not harder
        "damping:3": _s(30, 70),  # |log 3| = 1.0986: qualifies
        "gear:0.33": _s(20, 60),  # |log 0.33| = 1.1087: qualifies, larger
        "gear:0.25": _s(0, 10),  # the expert keeps 10 % < 50 %
        "gear:2": _s(56, 96),  # +12 %, expert -4 %: easier
        "damping:0.5": _s(54, 100),  # +8 % < 10 %
    }
    harder, easier = ["gear:0.5", "damping:3", "gear:0.33", "gear:0.25"], ["gear:2", "damping:0.5"]
    out = bench.pick_worlds(scores, harder, easier)
    assert out["harder"] == "damping:3" and out["easier"] == "gear:2"
    assert out["qualified"] == {"harder": ["damping:3", "gear:0.33"], "easier": ["gear:2"]}
    assert out["easier_by_physics_only"] is False


def test_ties_go_to_the_larger_drop_and_easier_falls_back_to_the_inverse():
    scores = {"original": _s(40, 80), "mass:2": _s(30, 70), "gear:0.5": _s(10, 50)}
    scores["mass:0.5"] = _s(41, 80)
    out = bench.pick_worlds(scores, ["mass:2", "gear:0.5"], ["mass:0.5"])
    assert out["harder"] == "gear:0.5"  # same |log F|; drop 30 > 10
    assert out["easier"] == "gear:2" and out["easier_by_physics_only"] is True


def test_no_harder_world_fails_the_gate():
    scores = {"original": _s(40, 80), "mass:2": _s(39, 80), "mass:0.5": _s(50, 80)}
    out = bench.pick_worlds(scores, ["mass:2"], ["mass:0.5"])
    assert out["harder"] is None and out["easier"] == "mass:0.5"


def test_non_positive_original_scores_are_refused():
    with pytest.raises(MapleError, match="must be\\s+positive"):
        bench.pick_worlds({"original": _s(-3, 80), "mass:2": _s(0, 0)}, ["mass:2"], ["mass:2"])


def test_worlds_end_to_end_on_pendulum(tmp_path, capsys):
    out = tmp_path / "w.json"
    argv = f"{WORLDS} --harder mass:1.5 --easier mass:0.5 --episodes 2 --out {out}"
    rc = bench.main(argv.split())
    assert rc == 0
    result = json.loads(out.read_text())
    assert set(result["worlds"]) == {"original", "mass:1.5", "mass:0.5"}
    again = bench.snapshot_returns("Pendulum-v1", SNAPS / "expert.pt", "mass:1.5", 2, 0)
    assert np.mean(again) == pytest.approx(result["worlds"]["mass:1.5"]["expert"]["mean"], abs=1e-3)
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == result["choice"]


def test_random_returns_are_seeded():
    first = bench.random_returns("Pendulum-v1", 2)
    assert first == bench.random_returns("Pendulum-v1", 2)


@pytest.mark.parametrize(
    "argv",
    [
        "worlds Pendulum-v1 --medium no.pt --expert no.pt --harder mass:2 --easier mass:0.5",
        f"{WORLDS} --harder mass:2,gravity:2 --easier mass:0.5",
        f"{WORLDS} --harder colour:2 --easier mass:0.5",
        f"{WORLDS} --harder mass:2 --easier mass:0.5 --episodes 1",
    ],
)
def test_bad_input_exits_2_with_one_line(argv, capsys):
    assert bench.main(argv.split()) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("claims_worlds: ")
