"""The demo (``make demo``) end to end at a tiny size: both algorithms, the parallel path."""

import importlib
import json
import math
from pathlib import Path

DEMO = Path(__file__).resolve().parents[1] / "recipes" / "demo.py"


def _demo_module(monkeypatch):
    """``recipes/demo.py`` imported by name, so that its second process (spawn) imports it too."""
    monkeypatch.syspath_prepend(str(DEMO.parent))
    return importlib.import_module("demo")


def test_demo_writes_a_strict_summary_with_both_algorithms(tmp_path, monkeypatch):
    demo = _demo_module(monkeypatch)
    flags = ["--out", str(tmp_path), "--size", "1500", "--epochs", "1", "--steps", "3"]
    flags += ["--eval-episodes", "1", "--eval-every", "1", "--wm-seconds", "5", "--members", "2"]
    flags += ["--parallel"]
    demo.main(flags)
    text = (tmp_path / "summary.json").read_text()
    summary = json.loads(text)
    assert "NaN" not in text and "Infinity" not in text
    assert summary["env"] == "Hopper-v5"
    assert math.isfinite(summary["behavior_normalized_score"])
    for algo in ("maple", "mopo"):
        for key in ("last_normalized_score", "best_normalized_score"):
            assert math.isfinite(summary[algo][key])
        assert summary[algo]["best_normalized_score"] >= summary[algo]["last_normalized_score"]
    assert summary["seconds"] > 0
    assert (tmp_path / "learning_curves.png").stat().st_size > 0
    assert (tmp_path / "mopo" / "checkpoints").is_dir()  # the second process wrote its run
