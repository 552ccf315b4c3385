"""bench/vs_d3rlpy.py --resume continues a killed run from its last evaluation: ours from its
checkpoint (the same curve as an uninterrupted run), d3rlpy's from its saved weights (its
curve kept, the rest trained on); a progress file of another run is refused."""

import importlib.util
import json
import logging
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("vs_d3rlpy", ROOT / "bench" / "vs_d3rlpy.py")
vs_d3rlpy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(vs_d3rlpy)


class Killed(Exception):
    """Stands for the process being killed right after its first kept evaluation."""


def _argv(path, out, lib, updates=40):
    return [
        "--dataset", str(path), "--algos", "bc", "--libs", lib, "--seeds", "0",
        "--updates", str(updates), "--eval-every", "20", "--episodes", "1", "--out", str(out),
    ]  # fmt: skip


def _kill_after_first(monkeypatch, obj, name):
    original, calls = getattr(obj, name), []

    def wrapped(*args, **kwargs):
        original(*args, **kwargs)
        calls.append(1)
        if len(calls) == 1:
            raise Killed

    monkeypatch.setattr(obj, name, wrapped)


def _curve(out):
    (run,) = json.loads((out / "results.json").read_text())["results"]
    return [(int(u), float(s)) for u, s in run["curve"]]


def test_ours_resumes_to_the_uninterrupted_curve(halfcheetah_5k, tmp_path, monkeypatch, caplog):
    path, _ = halfcheetah_5k
    vs_d3rlpy.main(_argv(path, tmp_path / "whole", "ours"))
    whole = _curve(tmp_path / "whole")
    out = tmp_path / "killed"
    with monkeypatch.context() as m:
        _kill_after_first(m, vs_d3rlpy._CpuClock, "save")
        with pytest.raises(Killed):
            vs_d3rlpy.main(_argv(path, out, "ours"))
    assert not (out / "results.json").exists()
    assert json.loads((out / "ours_bc_0" / "cpu_seconds.json").read_text())["epoch"] == 1
    with caplog.at_level(logging.INFO, logger="torchrl_maple.trainers.hooks"):
        vs_d3rlpy.main([*_argv(path, out, "ours"), "--resume"])
    assert "resumed from epoch 1" in caplog.text
    assert [u for u, _ in whole] == [20, 40]
    resumed = _curve(out)
    assert [u for u, _ in resumed] == [20, 40]
    assert [s for _, s in resumed] == pytest.approx([s for _, s in whole], abs=1e-6)


def test_d3rlpy_resumes_from_its_saved_weights(halfcheetah_5k, tmp_path, monkeypatch):
    pytest.importorskip("d3rlpy")
    path, _ = halfcheetah_5k
    out = tmp_path / "killed"
    with monkeypatch.context() as m:
        _kill_after_first(m, vs_d3rlpy, "_keep_d3rlpy_progress")
        with pytest.raises(Killed):
            vs_d3rlpy.main(_argv(path, out, "d3rlpy"))
    run_dir = out / "d3rlpy_bc_0"
    first = json.loads((run_dir / "progress.json").read_text())
    assert first["epoch"] == 1 and (run_dir / first["weights"]).is_file()
    evaluations = []
    evaluate = vs_d3rlpy.evaluate
    monkeypatch.setattr(
        vs_d3rlpy, "evaluate", lambda *a, **k: evaluations.append(1) or evaluate(*a, **k)
    )
    vs_d3rlpy.main([*_argv(path, out, "d3rlpy"), "--resume"])
    assert len(evaluations) == 1  # only the second half was trained and evaluated
    curve = _curve(out)
    assert [u for u, _ in curve] == [20, 40]
    assert curve[0][1] == pytest.approx(first["curve"][0][1], abs=1e-9)
    assert [p.name for p in run_dir.glob("model_*.pt")] == ["model_0002.pt"]
    # another run's progress (here: another update count) is refused, not continued
    (out / "results.json").unlink()
    with pytest.raises(SystemExit) as err:
        vs_d3rlpy.main([*_argv(path, out, "d3rlpy", updates=60), "--resume"])
    assert err.value.code == 2
