"""Loading runs no code from a file: sealed files are checked on their raw bytes, then read with
``torch.load(weights_only=True)``; crafted pickles are refused wherever the package reads."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import pickle
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from torchrl_maple import export_policy, load_policy
from torchrl_maple.behavior.policy import SnapshotPolicy
from torchrl_maple.checkpoint import load_checkpoint, save_checkpoint
from torchrl_maple.deploy.export import load_exported_policy
from torchrl_maple.deploy.policy import DeployedPolicy, build_policy_modules
from torchrl_maple.deploy.spec import PolicySpec
from torchrl_maple.errors import CheckpointError, ConfigError
from torchrl_maple.io import (
    LEGACY_SEALED_FORMAT,
    MAGIC,
    atomic_torch_save,
    convert_legacy_file,
    load_torch_file,
    main,
)
from torchrl_maple.world_model.file_format import load_world_model, save_world_model
from torchrl_maple.world_model.gaussian import GaussianEnsemble

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOTS = sorted((ROOT / "torchrl_maple" / "behavior" / "snapshots").glob("*/*.pt"))


class _Trap:
    """Unpickling calls ``open(marker, "w")``: the marker file appears if code ran."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _crafted(kind: str, marker: Path) -> bytes:
    """A file whose loading with ``weights_only=False`` would create ``marker``."""
    obj = {"format": "torchrl_maple.checkpoint/1", "kind": "maple", "trap": _Trap(marker)}
    if kind == "pickle":
        return pickle.dumps(obj, protocol=2)
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    if kind == "torch":
        return buffer.getvalue()
    payload = buffer.getvalue()  # "legacy": a valid sealed/1 wrapper around the trap
    sealed = {
        "format": LEGACY_SEALED_FORMAT,
        "sha256": hashlib.sha256(payload).hexdigest(),
        "nbytes": len(payload),
        "payload": payload,
    }
    outer = io.BytesIO()
    torch.save(sealed, outer)
    return outer.getvalue()


def test_the_trap_works_when_unpickled(tmp_path):
    """The crafted file would run code if unpickled: the tests below can fail."""
    marker = tmp_path / "ran"
    (tmp_path / "x.pt").write_bytes(_crafted("torch", marker))
    torch.load(tmp_path / "x.pt", weights_only=False)
    assert marker.exists()


def _tiny_policy() -> DeployedPolicy:
    spec = PolicySpec(
        algo="maple",
        observation_dim=3,
        action_dim=1,
        actor_hidden=[8, 8],
        action_low=[-2.0],
        action_high=[2.0],
        context_dim=4,
        hidden_size=8,
        env_id="Pendulum-v1",
    )
    torch.manual_seed(0)
    extractor, actor = build_policy_modules(spec)
    return DeployedPolicy(actor, extractor, spec)


LOADERS = {
    "checkpoint": lambda p: load_checkpoint(p),
    "trainer checkpoint": lambda p: load_checkpoint(p, "maple"),
    "world model": lambda p: load_world_model(p),
    "snapshot": lambda p: SnapshotPolicy(p),
    "policy": lambda p: load_policy(p),
    "torch file": lambda p: load_torch_file(p),
}


@pytest.mark.parametrize("kind", ["pickle", "torch", "legacy"])
@pytest.mark.parametrize("loader", sorted(LOADERS))
def test_a_crafted_pickle_is_refused_and_runs_nothing(tmp_path, kind, loader):
    marker = tmp_path / "ran"
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(_crafted(kind, marker))
    with pytest.raises(CheckpointError) as err:
        LOADERS[loader](path)
    assert not marker.exists()
    assert str(path) in str(err.value)
    if kind != "pickle":  # a torch file holding an object: the message says how to convert
        assert "python -m torchrl_maple.io convert" in str(err.value)


@pytest.mark.parametrize("name", ["policy.pt2", "policy.pt"])
def test_a_crafted_exported_policy_is_refused_and_runs_nothing(tmp_path, name):
    marker = tmp_path / "ran"
    path = tmp_path / name
    for kind in ("pickle", "torch"):
        data = _crafted(kind, marker)
        path.write_bytes(data)
        with pytest.raises(CheckpointError, match=r"\.json"):  # no description beside it
            load_exported_policy(path)
        # a forged description with the right checksum: still refused, nothing runs
        fmt = "torch.export" if name.endswith(".pt2") else "torchscript"
        meta = {"format": fmt, "sha256": hashlib.sha256(data).hexdigest(), "nbytes": len(data)}
        Path(f"{path}.json").write_text(json.dumps(meta))
        with pytest.raises(CheckpointError):
            load_exported_policy(path)
        assert not marker.exists()


@pytest.mark.parametrize("name", ["policy.pt2", "policy.pt"])
def test_exported_policy_round_trip_and_tampering(tmp_path, name):
    policy = _tiny_policy()
    out = export_policy(policy, tmp_path / name)
    step = load_exported_policy(out)
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    policy.reset()
    hidden, prev = torch.zeros(1, 1, 8), torch.zeros(1, 1)
    for row in obs:
        expected = policy.act(row)
        with torch.no_grad():
            prev, hidden = step(torch.as_tensor(row)[None], prev, hidden)
        np.testing.assert_allclose(prev[0].numpy(), expected, atol=1e-5)
    data = bytearray(Path(out).read_bytes())
    data[len(data) // 2] ^= 0x01
    Path(out).write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="checksum mismatch"):
        load_exported_policy(out)


def _rich_state() -> dict:
    """What trainers store: tensors, optimizer states, RNG states, NumPy scalars, a config."""
    return {
        "weights": {"w": torch.arange(6.0).reshape(2, 3)},
        "rng": {
            "torch": torch.get_rng_state(),
            "numpy": np.random.get_state(),
            "python": random.getstate(),
            "bit": np.random.default_rng(3).bit_generator.state,
        },
        "history": [{"loss": np.float32(0.5), "step": np.int64(3), "ok": True}],
        "run_config": {"algo": {"name": "maple", "hidden": [8, 8]}, "seed": 0},
        "raw": b"\x00\x01",
    }


def test_round_trip_keeps_every_value(tmp_path):
    state = _rich_state()
    save_checkpoint(tmp_path / "c.pt", "maple", state)
    assert (tmp_path / "c.pt").read_bytes().startswith(MAGIC)  # never a pickle first
    back = load_checkpoint(tmp_path / "c.pt", "maple")
    assert torch.equal(back["weights"]["w"], state["weights"]["w"])
    np.testing.assert_array_equal(back["rng"]["numpy"][1], state["rng"]["numpy"][1])
    assert back["rng"]["python"] == state["rng"]["python"]
    assert back["rng"]["bit"] == state["rng"]["bit"]
    assert back["history"] == state["history"] and back["run_config"] == state["run_config"]
    assert back["raw"] == b"\x00\x01" and back["kind"] == "maple"


def test_every_load_is_weights_only(tmp_path, monkeypatch):
    """The package never calls ``torch.load`` with ``weights_only=False``."""
    calls = []
    real = torch.load

    def spy(*args, **kwargs):
        calls.append(kwargs.get("weights_only"))
        return real(*args, **kwargs)

    monkeypatch.setattr(torch, "load", spy)
    save_checkpoint(tmp_path / "c.pt", "maple", _rich_state())
    load_checkpoint(tmp_path / "c.pt")
    model = GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=8, layers=1)
    load_world_model(save_world_model(tmp_path / "wm.pt", model))
    SnapshotPolicy(SNAPSHOTS[0])
    assert calls and all(flag is True for flag in calls)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bit_flips_and_truncation_are_refused(tmp_path, seed):
    path = tmp_path / "c.pt"
    save_checkpoint(path, "maple", _rich_state())
    good = path.read_bytes()
    rng = np.random.default_rng(seed)
    for pos in rng.integers(0, len(good), size=12):
        bad = bytearray(good)
        bad[pos] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(bad))
        with pytest.raises(CheckpointError):
            load_checkpoint(path)
    for cut in (len(good) - 1, len(good) // 2, len(MAGIC) + 3, 5):
        path.write_bytes(good[:cut])
        with pytest.raises(CheckpointError):
            load_checkpoint(path)
    path.write_bytes(good[: len(good) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(path)


def test_files_of_earlier_versions_still_load(tmp_path):
    obj = {"format": "torchrl_maple.checkpoint/1", "kind": "maple", "w": torch.ones(2)}
    (tmp_path / "legacy.pt").write_bytes(_legacy_sealed(obj))
    assert torch.equal(load_checkpoint(tmp_path / "legacy.pt")["w"], torch.ones(2))
    torch.save({"old": 1}, tmp_path / "plain.pt")
    assert load_torch_file(tmp_path / "plain.pt") == {"old": 1}
    payload = bytearray(_legacy_sealed(obj))  # a legacy file with a flipped payload byte
    payload[-200] ^= 0xFF
    (tmp_path / "bad.pt").write_bytes(bytes(payload))
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "bad.pt")


def _legacy_sealed(obj) -> bytes:
    inner = io.BytesIO()
    torch.save(obj, inner)
    payload = inner.getvalue()
    sealed = {
        "format": LEGACY_SEALED_FORMAT,
        "sha256": hashlib.sha256(payload).hexdigest(),
        "nbytes": len(payload),
        "payload": payload,
    }
    outer = io.BytesIO()
    torch.save(sealed, outer)
    return outer.getvalue()


def test_the_shipped_snapshots_load_safely():
    assert len(SNAPSHOTS) >= 21  # 7 qualities x HalfCheetah, Hopper, Walker2d (and any added)
    for path in SNAPSHOTS:
        policy = SnapshotPolicy(path, seed=0, deterministic=True)
        assert policy(np.zeros(policy.obs_dim, np.float32)).shape == (policy.act_dim,)


@dataclasses.dataclass
class _OldConfig:
    lr: float = 3e-4
    hidden: tuple = (8, 8)


def test_convert_a_trusted_legacy_file(tmp_path, capsys):
    old, new = tmp_path / "old.pt", tmp_path / "new.pt"
    state = {"format": "torchrl_maple.checkpoint/1", "kind": "maple", "config": _OldConfig()}
    state["w"] = torch.ones(3)
    old.write_bytes(_legacy_sealed(state))
    with pytest.raises(CheckpointError, match="convert"):
        load_checkpoint(old)  # holds a dataclass: refused, with the command to run
    assert main(["convert", str(old), str(new)]) == 0
    back = load_checkpoint(new, "maple")
    assert back["config"] == {"lr": 3e-4, "hidden": (8, 8)} and torch.equal(back["w"], state["w"])
    assert main(["convert", str(old), str(new)]) == 2  # NEW exists
    assert "exists" in capsys.readouterr().err
    assert main(["convert", str(old), str(new), "--overwrite"]) == 0
    assert main(["convert"]) == 2
    with pytest.raises(CheckpointError, match="not found"):
        convert_legacy_file(tmp_path / "missing.pt", tmp_path / "x.pt")
    with pytest.raises(ConfigError, match="exists"):
        convert_legacy_file(old, tmp_path)


def test_weights_only_false_is_refused(tmp_path):
    atomic_torch_save({"a": 1}, tmp_path / "a.pt")
    with pytest.raises(ConfigError, match="weights_only"):
        load_torch_file(tmp_path / "a.pt", weights_only=False)


def test_save_stores_plain_data_or_refuses(tmp_path):
    """What save_checkpoint writes always loads safely: configs and paths become plain data,
    anything else is refused when saving, not when resuming."""
    state = {"config": _OldConfig(), "dir": tmp_path, "dtype": torch.float32}
    save_checkpoint(tmp_path / "c.pt", "maple", state)
    back = load_checkpoint(tmp_path / "c.pt")
    assert back["config"] == {"lr": 3e-4, "hidden": (8, 8)} and back["dir"] == str(tmp_path)
    assert back["dtype"] is torch.float32
    with pytest.raises(CheckpointError, match=r"state\['gen'\].*not plain data"):
        save_checkpoint(tmp_path / "d.pt", "maple", {"gen": torch.Generator()})
    assert not (tmp_path / "d.pt").exists()


def test_a_run_config_naming_a_module_never_gets_it_imported(tmp_path, monkeypatch):
    """A run folder's `.hydra/config.yaml` may name the module that registers its algorithm
    (`algo.module`); load_policy refuses an unregistered one and never imports it."""
    marker = tmp_path / "imported"
    (tmp_path / "evil_algo_module.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("algo:\n  name: evil\n  module: evil_algo_module\n")
    with pytest.raises(ConfigError, match="import evil_algo_module"):
        load_policy(run)
    assert not marker.exists()
