"""The demo (``make demo``) end to end at a tiny size: both algorithms, the parallel path, the
deployment in the changed worlds."""

import importlib
import json
import math
import sys
from pathlib import Path

import numpy as np

DEMO = Path(__file__).resolve().parents[1] / "recipes" / "demo.py"


def _demo_module(monkeypatch):
    """``recipes/demo.py`` imported by name, so that its second process (spawn) imports it too."""
    monkeypatch.syspath_prepend(str(DEMO.parent))
    return importlib.import_module("demo")


def test_demo_writes_a_strict_summary_with_both_algorithms(tmp_path, monkeypatch):
    demo = _demo_module(monkeypatch)
    overrides = [f"out={tmp_path}", "size=1500", "epochs=1", "steps=3"]
    overrides += ["eval_episodes=1", "eval_every=1", "wm_epochs=3", "members=2", "adapt_episodes=2"]
    overrides += ["parallel=true", f"hydra.run.dir={tmp_path}/hydra"]
    monkeypatch.setattr(sys, "argv", [str(DEMO), *overrides])  # a hydra recipe reads sys.argv
    demo.main()
    text = (tmp_path / "summary.json").read_text()
    summary = json.loads(text)
    assert "NaN" not in text and "Infinity" not in text
    assert summary["env"] == "Pendulum-v1"
    assert math.isfinite(summary["behavior_normalized_score"])
    for algo in ("maple", "mopo"):
        for key in ("last_normalized_score", "best_normalized_score"):
            assert math.isfinite(summary[algo][key])
        assert summary[algo]["best_normalized_score"] >= summary[algo]["last_normalized_score"]
    assert summary["seconds"] > 0
    assert (tmp_path / "learning_curves.png").stat().st_size > 0
    assert (tmp_path / "mopo" / "checkpoints").is_dir()  # the second process wrote its run
    # the runs name their env, dataset and world model: they deploy without extra arguments
    from torchrl_maple import load_policy

    policy = load_policy(tmp_path / "maple")
    assert policy.spec.env_id == "Pendulum-v1"
    assert policy.spec.extra["dataset"].endswith(".hdf5")
    assert Path(policy.spec.extra["world_model"]) == (tmp_path / "world_model.pt").resolve()
    policy.reset()
    action = policy.act(np.zeros(policy.spec.observation_dim, dtype=np.float32))
    assert action.shape == (1,) and np.isfinite(action).all()
    # each policy deployed in the original world and the two changed ones (mass x 1.5 / x 0.5)
    adaptation = summary["adaptation"]
    assert adaptation["episodes"] == 2
    for algo in ("maple", "mopo"):
        scores = adaptation["scores"][algo]
        assert set(scores) == {"original", "harder", "easier"}
        assert all(math.isfinite(v) for v in scores.values())


def test_demo_worlds_are_the_claims_worlds_else_the_table5_cases(monkeypatch):
    demo = _demo_module(monkeypatch)
    assert demo.changed_worlds("Pendulum-v1") == {"harder": "mass:1.5", "easier": "mass:0.5"}
    assert demo.changed_worlds("Hopper-v5") == {
        "friction x 0.5": "friction:0.5",
        "friction x 1.5": "friction:1.5",
    }
    assert demo.changed_worlds("HumanoidStandup-v5") == {}
