"""Same seed, same run: two recipe runs with one seed give identical parameters (world model,
actor, critics, GRUs, alpha; a baseline's networks) and an identical summary; another seed gives
other parameters."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import torch

from torchrl_maple.io import load_torch_file

ROOT = Path(__file__).resolve().parents[1]


def _run(path: Path, out: Path, seed: int, algo: str = "maple") -> None:
    if algo == "maple":
        recipe, args = "maple.py", ["+experiment=smoke", "trainer.epochs=1"]
    else:
        recipe, args = "offline.py", [f"algo={algo}", "budget=smoke"]
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / recipe),
        *args,
        f"dataset.path={path}",
        f"seed={seed}",
        "progress=false",
        f"hydra.run.dir={out}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]


def _tensors(obj, prefix: str = "") -> dict[str, torch.Tensor]:
    """Every tensor in a (nested) checkpoint, by its path."""
    if isinstance(obj, torch.Tensor):
        return {prefix: obj}
    if not isinstance(obj, (dict, list, tuple)):
        return {}
    items = obj.items() if isinstance(obj, dict) else enumerate(obj)
    out = {}
    for key, value in items:
        out.update(_tensors(value, f"{prefix}/{key}"))
    return out


def _state(run: Path) -> dict[str, torch.Tensor]:
    state = {}
    for name in ("world_model.pt", "checkpoints/checkpoint.pt"):
        if not (run / name).exists():  # a baseline has no world model
            continue
        payload = load_torch_file(run / name)  # checksum checked, the sealed payload
        state.update(_tensors(payload, name))
    return state


def _summary(run: Path) -> dict:
    summary = json.loads((run / "summary.json").read_text())
    for key in ("seconds", "dataset", "world_model", "resolved_config"):
        summary.pop(key, None)  # wall-clock times and the run's own paths
    return summary


def test_same_seed_gives_identical_parameters_and_summary(halfcheetah_5k, tmp_path):
    path, _ = halfcheetah_5k
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        _run(path, tmp_path / name, seed)
    a, b, c = (_state(tmp_path / n) for n in "abc")
    assert a.keys() == b.keys() and len(a) > 20
    assert any("actor" in k or "policy" in k for k in a)  # the policy is in the checkpoint
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert _summary(tmp_path / "a") == _summary(tmp_path / "b")
    assert "last_return" in _summary(tmp_path / "a")
    floats = [k for k in a if a[k].is_floating_point() and a[k].numel() > 100]
    assert any(not torch.equal(a[k], c[k]) for k in floats)  # another seed: other weights


def test_same_seed_gives_identical_baseline_weights_and_summary(halfcheetah_5k, tmp_path):
    """The networks are initialised after the seed: IQL's actor, critic and value included."""
    path, _ = halfcheetah_5k
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        _run(path, tmp_path / name, seed, algo="iql")
    a, b, c = (_state(tmp_path / n) for n in "abc")
    assert a.keys() == b.keys() and len(a) > 10
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert _summary(tmp_path / "a") == _summary(tmp_path / "b")
    floats = [k for k in a if a[k].is_floating_point() and a[k].numel() > 100]
    assert any(not torch.equal(a[k], c[k]) for k in floats)
