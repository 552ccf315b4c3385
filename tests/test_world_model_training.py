"""Training the dynamics ensemble: learning, early stopping, elites, save/load."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_maple.checkpoint import load_checkpoint
from torchrl_maple.data import OfflineDataset
from torchrl_maple.world_model.training import (
    _BestWeights,
    load_world_model,
    save_world_model,
    train_world_model,
)

NOISE_OBS, NOISE_REW = 0.1, 0.05


def linear_dataset(n=3000, do=3, da=2, seed=0, env_id="linear-v0") -> OfflineDataset:
    """``s' = s + A s + B a + N(0, 0.1^2)``, ``r = w.s + N(0, 0.05^2)``: a known noisy system."""
    g = torch.Generator().manual_seed(seed)
    a_mat = 0.3 * torch.randn(do, do, generator=torch.Generator().manual_seed(99))
    b_mat = 0.5 * torch.randn(da, do, generator=torch.Generator().manual_seed(98))
    w = torch.randn(do, generator=torch.Generator().manual_seed(97))
    obs = torch.randn(n, do, generator=g)
    act = torch.rand(n, da, generator=g) * 2 - 1
    nxt = obs + obs @ a_mat + act @ b_mat + NOISE_OBS * torch.randn(n, do, generator=g)
    rew = (obs @ w + NOISE_REW * torch.randn(n, generator=g)).unsqueeze(-1)
    false = torch.zeros(n, 1, dtype=torch.bool)
    data = TensorDict(
        {
            "observation": obs,
            "action": act,
            "prev_action": torch.zeros(n, da),
            "episode": torch.arange(n),
            "step_count": torch.zeros(n, dtype=torch.long),
            "next": {
                "observation": nxt,
                "reward": rew,
                "terminated": false,
                "truncated": ~false,
                "done": ~false,
            },
        },
        [n],
    )
    return OfflineDataset(data=data, metadata={"env_id": env_id})


@pytest.fixture(scope="module")
def trained():
    torch.manual_seed(0)
    ds = linear_dataset()
    model, report = train_world_model(
        ds,
        num_members=5,
        num_elites=3,
        hidden=32,
        layers=2,
        patience=3,
        max_epochs=60,
        batch_size=64,
        lr=3e-3,
        progress=False,
    )
    return ds, model, report


def test_learns_a_noisy_linear_system_to_the_noise_floor(trained):
    ds, model, report = trained
    floor = (NOISE_REW**2 + 3 * NOISE_OBS**2) / 4  # mean per-dim noise variance
    assert report["holdout_mse_elites"] < 1.6 * floor, report["holdout_mse_elites"]
    obs, act = ds.data["observation"][:500], ds.data["action"][:500]
    _, logvar = model(obs, act)
    std = (0.5 * logvar[model.elites]).exp().mean(dim=(0, 1))
    true = torch.tensor([NOISE_REW] + [NOISE_OBS] * 3)
    assert torch.allclose(std, true, rtol=0.35), std
    assert report["normalized_mse"] < 0.05


def test_elites_are_the_lowest_mse_members(trained):
    _, model, report = trained
    mse = torch.tensor(report["holdout_mse"])
    assert sorted(report["elites"]) == sorted(torch.argsort(mse)[:3].tolist())
    assert model.elites.tolist() == report["elites"]
    assert (
        mse[report["elites"]].max() <= mse[[i for i in range(5) if i not in report["elites"]]].min()
    )


def test_early_stopping_restores_each_members_best_weights(trained):
    _, _, report = trained
    history = torch.tensor(report["history"])  # [epochs, E]
    final = torch.tensor(report["holdout_mse"])
    # each member ends at (within the 1% improvement rule) its best holdout MSE ever seen
    assert (final <= history.min(0).values * 1.0102 + 1e-7).all()
    assert torch.isclose(history, final.expand_as(history), rtol=1e-4).any(0).all()
    # stopping: the last `patience` epochs improved no member
    best = history[:-3].min(0).values
    assert ((best - history[-3:]) / best <= 0.01).all() or report["epochs"] == 60


def test_best_weights_keep_and_restore_per_member():
    from torchrl_maple.world_model import GaussianEnsemble

    model = GaussianEnsemble(2, 1, num_members=3, hidden=4, layers=1)
    keeper = _BestWeights(model, torch.tensor([1.0, 1.0, 1.0]))
    w0 = model.trunk.output_layer.weight.detach().clone()
    model.trunk.output_layer.weight.data += 1.0
    improved = keeper.update(torch.tensor([0.5, 2.0, 0.995]))  # only member 0 improves > 1%
    assert improved.tolist() == [True, False, False]
    model.trunk.output_layer.weight.data += 1.0
    keeper.restore()
    w = model.trunk.output_layer.weight.detach()
    torch.testing.assert_close(w[0], w0[0] + 1.0)
    torch.testing.assert_close(w[1:], w0[1:])


def test_save_load_round_trip(tmp_path, trained):
    ds, model, _ = trained
    path = save_world_model(tmp_path / "wm.pt", model, ds, config={"note": "test"})
    loaded = load_world_model(path, ds)
    obs, act = ds.data["observation"][:9], ds.data["action"][:9]
    for a, b in zip(model(obs, act), loaded(obs, act)):
        torch.testing.assert_close(a, b)
    assert loaded.elites.tolist() == model.elites.tolist()
    torch.testing.assert_close(loaded.input_std, model.input_std)
    assert loaded.config_saved == {"note": "test"}


def test_load_onto_mismatched_data_fails_clearly(tmp_path, trained):
    ds, model, _ = trained
    path = save_world_model(tmp_path / "wm.pt", model, ds)
    with pytest.raises(ValueError, match="obs_dim=3, act_dim=2 but the dataset .* obs_dim=4"):
        load_world_model(path, linear_dataset(n=50, do=4))
    other = linear_dataset(n=50, seed=5)
    load_world_model(path, other)  # same dims, other data: a warning only
    with pytest.raises(ValueError, match="another dataset"):
        load_world_model(path, other, strict_fingerprint=True)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_world_model(tmp_path / "missing.pt")


def test_bad_arguments_fail_clearly():
    ds = linear_dataset(n=50)
    with pytest.raises(ValueError, match="holdout_size"):
        train_world_model(ds, num_members=2, holdout_size=50, progress=False)
    with pytest.raises(ValueError, match="num_elites"):
        train_world_model(ds, num_members=2, num_elites=3, progress=False)


def test_recipe_smoke(tmp_path):
    """``recipes/train_world_model.py dataset=smoke world_model=smoke`` writes model + summary."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cmd = [
        sys.executable,
        str(root / "recipes" / "train_world_model.py"),
        "dataset=smoke",
        "world_model=smoke",
        "dataset.generate_size=1200",
        "world_model.max_epochs=2",
        "progress=false",
        f"hydra.run.dir={tmp_path}",
    ]
    subprocess.run(cmd, check=True, cwd=root, capture_output=True, timeout=300)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["epochs"] == 2 and len(summary["holdout_mse"]) == 3
    assert len(summary["elites"]) == 2 and summary["env_id"] == "HalfCheetah-v5"
    model = load_world_model(tmp_path / "world_model.pt")
    assert (model.obs_dim, model.act_dim) == (17, 6)


# --------------------------------------------------------------------------- resume
RESUME_KW = dict(num_members=3, num_elites=2, hidden=16, layers=2, batch_size=64, progress=False)


def test_a_resumed_training_equals_an_uninterrupted_one(tmp_path):
    """2 epochs, "killed", resumed to 5 == 5 epochs in one go: weights, history, elites."""
    ds = linear_dataset(n=1200)
    whole, whole_report = train_world_model(ds, max_epochs=5, patience=50, seed=3, **RESUME_KW)
    ckpt = tmp_path / "checkpoints" / "wm.pt"
    train_world_model(ds, max_epochs=2, patience=50, seed=3, checkpoint=ckpt, **RESUME_KW)
    state = load_checkpoint(ckpt, "world_model_training")
    assert state["kind"] == "world_model_training" and state["epoch"] == 2
    resumed, report = train_world_model(
        ds, max_epochs=5, patience=50, seed=3, checkpoint=ckpt, resume=True, **RESUME_KW
    )
    assert report["epochs"] == 5 and len(report["history"]) == 5
    assert report["history"] == whole_report["history"]
    assert report["elites"] == whole_report["elites"]
    for name, value in whole.state_dict().items():
        assert torch.equal(value, resumed.state_dict()[name]), name
    # without resume=True the file is ignored (and overwritten): a fresh start
    _, fresh = train_world_model(ds, max_epochs=1, seed=3, checkpoint=ckpt, **RESUME_KW)
    assert fresh["history"] == whole_report["history"][:1]


def test_the_seconds_cap_counts_the_runs_before_a_resume(tmp_path):
    """The resumed run starts from the seconds its checkpoint holds: a cap below them stops it
    before any epoch, and its report counts them. Compared with the checkpoint's own count (the
    first run's report is taken a moment after its final save), so no wall-clock race."""
    from torchrl_maple.checkpoint import load_checkpoint
    from torchrl_maple.world_model.resume import KIND

    ds = linear_dataset(n=600)
    ckpt = tmp_path / "wm.pt"
    train_world_model(ds, max_epochs=2, checkpoint=ckpt, **RESUME_KW)
    saved = load_checkpoint(ckpt, KIND)["seconds"]
    assert saved > 0
    _, again = train_world_model(
        ds, max_epochs=10, max_seconds=saved / 2, checkpoint=ckpt, resume=True, **RESUME_KW
    )
    assert again["epochs"] == 2 and again["seconds"] >= saved


@pytest.mark.parametrize(
    ("change", "named"),
    [({"hidden": 24}, "hidden: 16 -> 24"), ({"seed": 1}, "seed: 0 -> 1"), ({"n": 900}, "dataset")],
)
def test_a_resume_with_other_settings_or_data_is_refused(tmp_path, change, named):
    ckpt = tmp_path / "wm.pt"
    train_world_model(linear_dataset(n=600), max_epochs=1, checkpoint=ckpt, **RESUME_KW)
    kw = {**RESUME_KW, "hidden": change.get("hidden", 16)}
    ds = linear_dataset(n=change.get("n", 600))
    with pytest.raises(ValueError, match="world-model training checkpoint") as err:
        train_world_model(
            ds, max_epochs=2, seed=change.get("seed", 0), checkpoint=ckpt, resume=True, **kw
        )
    assert named in str(err.value) and "delete that file" in str(err.value)


def test_make_world_model_resumes_and_then_deletes_the_training_state(tmp_path):
    """The recipes' factory: resume from ``<run>/checkpoints/world_model_training.pt``, save
    ``world_model.pt``, delete the training state."""
    from omegaconf import OmegaConf

    from torchrl_maple.cli import make_world_model

    ds = linear_dataset(n=600)
    ckpt = tmp_path / "checkpoints" / "world_model_training.pt"
    train_world_model(ds, max_epochs=2, patience=50, checkpoint=ckpt, **RESUME_KW)
    cfg = {k: v for k, v in RESUME_KW.items() if k != "progress"}
    cfg = OmegaConf.create({**cfg, "max_epochs": 3, "patience": 50, "checkpoint_seconds": 0})
    model, report = make_world_model(cfg, ds, tmp_path, resume=True, progress=False)
    assert report["epochs"] == 3 and not ckpt.exists()
    assert load_world_model(tmp_path / "world_model.pt").num_members == 3


def test_a_resume_logs_each_epoch_once(tmp_path):
    """Killed after logging epoch 3 with its checkpoint at epoch 2: the resumed run drops the
    CSV row of epoch 3 before logging it again."""
    import shutil

    from torchrl.record.loggers.csv import CSVLogger

    ds = linear_dataset(n=600)
    ckpt, kept = tmp_path / "wm.pt", tmp_path / "wm_epoch2.pt"
    logger = CSVLogger("wm", log_dir=str(tmp_path / "logs"))
    kw = {**RESUME_KW, "patience": 50, "checkpoint": ckpt, "logger": logger}
    train_world_model(ds, max_epochs=2, **kw)
    shutil.copy(ckpt, kept)
    train_world_model(ds, max_epochs=3, resume=True, **kw)
    shutil.copy(kept, ckpt)  # as if killed after epoch 3, before its checkpoint
    train_world_model(ds, max_epochs=4, resume=True, **kw)
    csv = next((tmp_path / "logs").rglob("world_model/train_loss.csv"))
    steps = [int(float(line.split(",")[0])) for line in csv.read_text().splitlines()]
    assert steps == [1, 2, 3, 4]


def test_recipe_killed_mid_training_resumes(tmp_path):
    """``recipes/train_world_model.py`` killed (SIGKILL) after a checkpoint, rerun with
    ``resume=true``: it continues from that epoch, saves the model, deletes the training state
    and logs every epoch once."""
    import json
    import subprocess
    import sys
    import time
    from pathlib import Path

    from torchrl_maple.data import collect_dataset

    root = Path(__file__).resolve().parents[1]
    data = tmp_path / "hc.hdf5"
    collect_dataset("HalfCheetah-v5", 1500, seed=0, path=data, progress=False)
    run = tmp_path / "run"
    ckpt = run / "checkpoints" / "world_model_training.pt"
    cmd = [
        sys.executable,
        str(root / "recipes" / "train_world_model.py"),
        f"dataset.path={data}",
        "world_model=smoke",
        "world_model.checkpoint_seconds=0",
        "world_model.patience=1000",
        "progress=false",
        f"hydra.run.dir={run}",
    ]
    proc = subprocess.Popen([*cmd, "world_model.max_epochs=100000"], cwd=root)
    try:
        deadline = time.monotonic() + 240
        while not ckpt.is_file() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ckpt.is_file(), "no checkpoint was written"
    finally:
        proc.kill()
        proc.wait()
    epoch = load_checkpoint(ckpt, "world_model_training")["epoch"]
    assert not (run / "world_model.pt").exists() and epoch >= 1
    out = subprocess.run(
        [*cmd, f"world_model.max_epochs={epoch + 2}", "resume=true"],
        cwd=root, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"resumed from epoch {epoch} " in out.stderr + out.stdout
    assert json.loads((run / "summary.json").read_text())["epochs"] == epoch + 2
    assert not ckpt.exists() and (run / "world_model.pt").is_file()
    csv = next(run.rglob("world_model/train_loss.csv"))
    steps = [int(float(line.split(",")[0])) for line in csv.read_text().splitlines()]
    assert steps == list(range(1, epoch + 3))
