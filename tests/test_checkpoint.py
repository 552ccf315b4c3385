"""The one checkpoint format: round trip, kinds, clear errors, legacy files, atomic writes."""

from __future__ import annotations

import json
import os

import pytest
import torch

from torchrl_maple.checkpoint import (
    FORMAT,
    CheckpointError,
    check_run_folder,
    load_checkpoint,
    save_checkpoint,
)
from torchrl_maple.errors import ConfigError


def test_round_trip_and_kind_check(tmp_path):
    path = save_checkpoint(tmp_path / "a" / "ck.pt", "maple", {"epoch": 3, "w": torch.ones(2)})
    assert os.listdir(tmp_path / "a") == ["ck.pt"]  # no temporary file left behind
    payload = load_checkpoint(path, "maple")
    assert payload["format"] == FORMAT and payload["kind"] == "maple" and payload["epoch"] == 3
    assert torch.equal(payload["w"], torch.ones(2)) and "torch" in payload["versions"]
    assert load_checkpoint(path, ("world_model", "maple"))["epoch"] == 3
    with pytest.raises(CheckpointError, match="'maple' checkpoint, not world_model"):
        load_checkpoint(path, "world_model")
    with pytest.raises(ValueError, match="reserved"):
        save_checkpoint(tmp_path / "b.pt", "maple", {"kind": "x"})


def test_bad_files_fail_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "text.pt").write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path / "text.pt")
    torch.save({"format": "someone-else/1"}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a torchrl_maple checkpoint"):
        load_checkpoint(tmp_path / "other.pt")


def test_legacy_world_model_files_still_load(tmp_path):
    from torchrl_maple.world_model import GaussianEnsemble
    from torchrl_maple.world_model.file_format import load_world_model

    model = GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=4, layers=1)
    legacy = {
        "format": "torchrl_maple.world_model/1",
        "model_config": model.config(),
        "state_dict": model.state_dict(),
        "elites": model.elites.tolist(),
        "fingerprint": None,
        "config": {},
    }
    torch.save(legacy, tmp_path / "old.pt")
    loaded = load_world_model(tmp_path / "old.pt")
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value)


def test_legacy_behavior_checkpoints_still_load(tmp_path):
    old = {"env_id": "Hopper-v5", "step": 7, "loss": {}, "optimizers": {}, "buffer": None}
    old["rng"] = {}
    torch.save(old, tmp_path / "checkpoint.pt")
    payload = load_checkpoint(tmp_path / "checkpoint.pt", "behavior_sac")
    assert payload["kind"] == "behavior_sac" and payload["step"] == 7


@pytest.mark.parametrize(
    "name", ["checkpoints/checkpoint.pt", "checkpoints/world_model_training.pt", "world_model.pt"]
)
def test_a_new_run_refuses_a_folder_with_an_earlier_runs_state(tmp_path, name):
    candidates = [tmp_path / n for n in ("checkpoints/checkpoint.pt", name)]
    check_run_folder(False, tmp_path, candidates)  # an empty folder: a new run
    (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / name).write_bytes(b"x")
    with pytest.raises(ConfigError, match="earlier, unfinished run.*resume=true") as err:
        check_run_folder(False, tmp_path, candidates)
    assert err.value.key == "hydra.run.dir" and name in str(err.value)
    (tmp_path / "summary.json").write_text(json.dumps({"status": "stopped"}))
    with pytest.raises(ConfigError, match="earlier, unfinished run"):
        check_run_folder(False, tmp_path, candidates)
    (tmp_path / "summary.json").write_text(json.dumps({"status": "finished", "algo": "bc"}))
    with pytest.raises(ConfigError, match="earlier, finished run"):
        check_run_folder(False, tmp_path, candidates)
    check_run_folder(True, tmp_path, candidates)  # continues it


def test_resume_needs_a_state_and_a_checkpoint_dir_elsewhere_is_guarded_too(tmp_path):
    run_dir, elsewhere = tmp_path / "run", tmp_path / "shared" / "ck"
    candidates = [elsewhere / "checkpoint.pt", run_dir / "world_model.pt"]
    with pytest.raises(ConfigError, match="nothing to resume in .*checkpoint.pt") as err:
        check_run_folder(True, run_dir, candidates)
    assert err.value.key == "resume"
    elsewhere.mkdir(parents=True)
    (elsewhere / "checkpoint.pt").write_bytes(b"x")
    with pytest.raises(ConfigError, match="earlier, unfinished run") as err:
        check_run_folder(False, run_dir, candidates)
    assert err.value.key == "checkpoint_dir" and str(elsewhere) in str(err.value)
    assert "give a new checkpoint_dir" in str(err.value)
    check_run_folder(True, run_dir, candidates)
