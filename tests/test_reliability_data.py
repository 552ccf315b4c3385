"""Bad data and bad files get one clear typed error naming the thing; JSON is always strict.

Classes of issue 14: values that are not finite as float32, wrong shapes and dtypes, data that
does not fit the env, datasets too small, unreadable or corrupted checkpoint and world-model
files, and NaN/inf in JSON.
"""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest
import torch

from torchrl_maple import keys as K
from torchrl_maple.behavior.manifest import SNAPSHOT_DIR, load_manifest
from torchrl_maple.behavior.policy import SnapshotPolicy
from torchrl_maple.configs import MapleTrainerConfig, ModelEnvConfig, WorldModelTrainingConfig
from torchrl_maple.data import OfflineDataset, collect_dataset, read_d4rl
from torchrl_maple.data.checks import check_dataset_env, check_dataset_size, dataset_plan
from torchrl_maple.errors import (
    CheckpointError,
    CheckpointNotFoundError,
    ConfigError,
    DatasetError,
    MapleError,
)
from torchrl_maple.io import atomic_torch_save, atomic_write_json, load_torch_file, to_strict_json
from torchrl_maple.world_model.file_format import dataset_fingerprint
from torchrl_maple.world_model.training import load_world_model, save_world_model


def _write(path, n=20, obs_dim=3, act_dim=1, **override):
    rng = np.random.default_rng(0)
    arrays = {
        "observations": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": np.zeros(n, bool),
    }
    arrays["next_observations"] = np.concatenate(
        [arrays["observations"][1:], arrays["observations"][:1]]
    )
    arrays.update(override)
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            f.create_dataset(key, data=value)
    return path


@pytest.mark.parametrize(
    ("override", "key", "message"),
    [
        ({"rewards": np.full(20, 1e300)}, "rewards", "as float32"),  # finite float64, inf float32
        ({"observations": np.full((20, 3), -1e39)}, "observations", "as float32"),
        ({"terminals": np.array([b"no"] * 20)}, "terminals", "flags stored as"),
        ({"timeouts": np.full(20, 0.5)}, "timeouts", "0 or 1"),
        ({"next_observations": np.zeros((20, 4), np.float32)}, "next_observations", "width 4"),
        ({"rewards": np.zeros((20, 2), np.float32)}, "rewards", r"\[N\] or \[N, 1\]"),
        ({"actions": np.array([[b"a"]] * 20)}, "actions", "not numeric"),
    ],
)
def test_reader_rejects_bad_arrays(tmp_path, override, key, message):
    path = _write(tmp_path / "bad.hdf5", **override)
    with pytest.raises(DatasetError, match=rf"bad.hdf5 \[{key}\]: .*{message}") as err:
        read_d4rl(path)
    assert isinstance(err.value, MapleError) and isinstance(err.value, ValueError)


@pytest.fixture(scope="module")
def cheetah():
    return collect_dataset("HalfCheetah-v5", 60, seed=0, progress=False)


def test_dataset_must_fit_the_env(cheetah):
    check_dataset_env(cheetah, "HalfCheetah-v5")  # fits
    with pytest.raises(DatasetError, match=r"\[observations\]: dimension 17 .*Hopper-v5.*11"):
        check_dataset_env(cheetah, "Hopper-v5", allow_env_mismatch=True)
    # same dims, but the metadata names another env: an error unless explicitly allowed
    with pytest.raises(ConfigError, match="env_id='Walker2d-v5'.*'HalfCheetah-v5'.*allow_env"):
        check_dataset_env(cheetah, "Walker2d-v5")
    check_dataset_env(cheetah, "Walker2d-v5", allow_env_mismatch=True)
    wide = cheetah.data.clone()
    wide[K.ACTION][7, 2] = 3.0  # HalfCheetah's box is [-1, 1]
    bad = OfflineDataset(wide, metadata=dict(cheetah.metadata), path="hc.hdf5")
    with pytest.raises(DatasetError, match=r"hc.hdf5 \[actions\]: action 3 at row 7, dim 2"):
        check_dataset_env(bad, "HalfCheetah-v5")
    edge = cheetah.data.clone()
    edge[K.ACTION][0, 0] = 1.005  # within the 1% tolerance
    check_dataset_env(OfflineDataset(edge, metadata=dict(cheetah.metadata)), "HalfCheetah-v5")


def test_too_small_dataset_and_bad_settings_name_the_entry():
    for n in (1, 2, 4):
        with pytest.raises(DatasetError, match="dataset too small: .* transitions"):
            check_dataset_size(n)
    check_dataset_size(5)
    with pytest.raises(DatasetError, match="dataset too small"):
        check_dataset_size(50, holdout_size=50)
    cases = [
        (MapleTrainerConfig, {"epochs": -1}, "trainer.epochs=-1"),
        (MapleTrainerConfig, {"batch_size": 0}, "trainer.batch_size=0"),
        (MapleTrainerConfig, {"real_ratio": 1.5}, r"trainer.real_ratio=1.5: must be in \[0.0"),
        (MapleTrainerConfig, {"eval_every": 0}, "trainer.eval_every=0"),
        (MapleTrainerConfig, {"lr": float("nan")}, "trainer.lr=nan: must be a finite"),
        (MapleTrainerConfig, {"epochs": 2.5}, "trainer.epochs=2.5: must be an integer"),
        (ModelEnvConfig, {"termination": "nosuch"}, "algo.termination='nosuch'"),
        (ModelEnvConfig, {"member_choice": "any"}, "algo.member_choice='any': unknown"),
        (WorldModelTrainingConfig, {"num_members": 3, "num_elites": 5}, "world_model.num_elites"),
        (WorldModelTrainingConfig, {"lr": 0}, "world_model.lr=0"),
    ]
    for config, section, message in cases:
        with pytest.raises(ConfigError, match=message):
            config(**section)


def test_generation_needs_an_explicit_option(tmp_path):
    typo = tmp_path / "hc-medum.hdf5"
    with pytest.raises(DatasetError, match="hc-medum.hdf5: file not found.*generate=true"):
        dataset_plan(typo, generate_env="HalfCheetah-v5")  # a preset's env is not enough
    existing = _write(tmp_path / "mine.hdf5")
    with pytest.raises(ConfigError, match="mine.hdf5 exists and generating would overwrite"):
        dataset_plan(existing, generate=True, generate_env="HalfCheetah-v5")
    assert dataset_plan(typo, generate=True, generate_env="HalfCheetah-v5") == (str(typo), True)
    path, generate = dataset_plan(None, generate_env="Hopper-v5", default_dir=tmp_path, size=9)
    assert path == str(tmp_path / "Hopper-v5_random_9.hdf5") and generate
    with pytest.raises(ConfigError, match="dataset.path=None: no dataset given"):
        dataset_plan(None)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    from torchrl_maple.world_model.training import train_world_model

    ds = collect_dataset("Pendulum-v1", 200, seed=0, progress=False)
    model, report = train_world_model(
        ds, num_members=2, num_elites=1, hidden=8, layers=1, max_epochs=1, progress=False
    )
    path = tmp_path_factory.mktemp("wm") / "world_model.pt"
    save_world_model(path, model, ds, report=report)
    return path, ds, report


def _damage(src, dst, how: str):
    data = bytearray(src.read_bytes())
    if how == "truncated":
        data = data[: len(data) // 2]
    elif how == "empty":
        data = bytearray()
    elif how == "text":
        data = bytearray(b"this is not a world model\n")
    elif how.startswith("flip"):  # one bit in the middle of the stored weights
        data[len(data) // 2 + int(how[4:])] ^= 0x10
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("how", ["truncated", "empty", "text", "flip0", "flip7", "flip-400"])
def test_damaged_world_model_file_is_one_clear_error(model_file, tmp_path, how):
    path, ds, _ = model_file
    bad = _damage(path, tmp_path / f"wm-{how}.pt", how)
    with pytest.raises(CheckpointError, match=rf"wm-{how}.pt: ") as err:
        load_world_model(bad, ds)
    assert "Fix:" in str(err.value)


def test_world_model_file_keeps_its_report_and_checksum(model_file, tmp_path):
    path, ds, report = model_file
    model = load_world_model(path, ds)
    assert model.report_saved["holdout_mse_elites"] == report["holdout_mse_elites"]
    with pytest.raises(CheckpointNotFoundError, match="missing.pt: world model file not found"):
        load_world_model(tmp_path / "missing.pt")
    other = collect_dataset("HalfCheetah-v5", 20, seed=0, progress=False)
    with pytest.raises(CheckpointError, match="obs_dim=3, act_dim=1 but the dataset"):
        load_world_model(path, other)
    assert dataset_fingerprint(ds)["n_transitions"] == 200


def test_sealed_file_roundtrip_and_legacy_files(tmp_path):
    obj = {"w": torch.arange(5.0), "rng": np.random.get_state()}
    atomic_torch_save(obj, tmp_path / "a.pt")
    assert torch.equal(load_torch_file(tmp_path / "a.pt")["w"], obj["w"])
    torch.save({"old": 1}, tmp_path / "legacy.pt")  # written before checksums: still loads
    assert load_torch_file(tmp_path / "legacy.pt") == {"old": 1}
    assert not list(tmp_path.glob(".*tmp*"))


def test_shipped_behaviour_snapshots_keep_loading():
    manifest = load_manifest(SNAPSHOT_DIR)
    assert manifest
    for env_id, entry in manifest.items():
        for snap in entry["snapshots"].values():
            policy = SnapshotPolicy(SNAPSHOT_DIR / snap["file"])
            assert policy.obs_dim > 0, env_id


def test_json_is_strict(tmp_path):
    obj = {
        "nan": float("nan"),
        "inf": [float("inf"), -math.inf, 1.5],
        "np": np.float32("nan"),
        "tensor": torch.tensor([1.0, float("nan")]),
        "int": np.int64(3),
        "none": None,
    }
    path = atomic_write_json(obj, tmp_path / "s.json")

    def refuse(name):
        raise AssertionError(f"non-strict JSON constant {name}")

    loaded = json.loads(path.read_text(), parse_constant=refuse)
    assert loaded == {
        "nan": None,
        "inf": [None, None, 1.5],
        "np": None,
        "tensor": [1.0, None],
        "int": 3,
        "none": None,
    }
    assert to_strict_json((1, {2: float("nan")})) == [1, {"2": None}]
