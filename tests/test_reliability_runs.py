"""Runs: bad settings are rejected before any expensive work, NaN stops training with a usable
checkpoint and strict JSON, and a resume refuses to mix configs (issue 14)."""

from __future__ import annotations

import importlib.util
import inspect
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tiny_parts import tiny_loss_and_env

from torchrl_maple.cli import user_errors
from torchrl_maple.data import collect_dataset
from torchrl_maple.errors import CheckpointError, ConfigError, MapleError, NonFiniteError
from torchrl_maple.trainers import Checkpointing, LogMetrics, MapleConfig, MapleTrainer
from torchrl_maple.trainers.checkpoint import load_trainer
from torchrl_maple.world_model import train_world_model

ROOT = Path(__file__).resolve().parents[1]


def run_recipe(name: str, overrides: list[str], monkeypatch, capsys) -> tuple[int, str]:
    """Run ``recipes/<name>.py`` in this process; returns (exit status, stderr)."""
    path = ROOT / "recipes" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.syspath_prepend(str(path.parent))
    spec.loader.exec_module(module)
    inspect.unwrap(module.main).__module__ = "__main__"  # hydra finds config/ by the file
    monkeypatch.setattr(sys, "argv", [str(path), *overrides])
    capsys.readouterr()
    loggers = [logging.getLogger(), logging.getLogger("torchrl")]
    saved = [(lg, list(lg.handlers), lg.level) for lg in loggers]
    try:
        module.main()
        code = 0
    except SystemExit as exit_:
        code = exit_.code
    finally:  # hydra's job logging leaves handlers on this test's captured streams
        for lg, handlers, level in saved:
            lg.handlers[:] = handlers
            lg.setLevel(level)
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("trainer.epochs=-1", "trainer.epochs=-1"),
        ("trainer.batch_size=0", "trainer.batch_size=0"),
        ("trainer.real_ratio=1.5", "trainer.real_ratio=1.5"),
        ("trainer.eval_every=0", "trainer.eval_every=0"),
        ("algo.termination=nosuch", "algo.termination='nosuch'"),
        ("env_id=Hopper-v5", "[observations]: dimension 17"),
        ("env_id=Walker2d-v5", "env_id='Walker2d-v5'"),
        ("world_model.num_elites=9", "world_model.num_elites=9"),
    ],
)
def test_maple_rejects_bad_settings_before_the_world_model(
    halfcheetah_5k, tmp_path, monkeypatch, capsys, override, named
):
    path, _ = halfcheetah_5k
    args = [
        "+experiment=smoke",
        "progress=false",
        f"dataset.path={path}",
        f"hydra.run.dir={tmp_path}",
    ]
    code, err = run_recipe("maple", [*args, override], monkeypatch, capsys)
    assert code == 2 and named in err and "Fix:" in err, err
    assert (
        "Traceback" not in err and sum(line.startswith("error:") for line in err.splitlines()) == 1
    )
    assert not (tmp_path / "world_model.pt").exists() and not (tmp_path / "checkpoints").exists()


def test_no_silent_generation_under_a_users_path(tmp_path, monkeypatch, capsys):
    typo = tmp_path / "halfcheetah-medum.hdf5"
    args = ["+experiment=smoke", f"dataset.path={typo}", f"hydra.run.dir={tmp_path / 'run'}"]
    code, err = run_recipe("maple", args, monkeypatch, capsys)
    assert code == 2 and "halfcheetah-medum.hdf5: file not found" in err, err
    assert not typo.exists() and not list(tmp_path.rglob("*.hdf5"))
    tiny = collect_dataset("Pendulum-v1", 3, seed=0, path=tmp_path / "tiny.hdf5", progress=False)
    args = [f"dataset.path={tiny.path}", f"hydra.run.dir={tmp_path / 'wm'}"]
    code, err = run_recipe("train_world_model", args, monkeypatch, capsys)
    assert code == 2 and "tiny.hdf5: dataset too small: 3 transitions" in err, err
    assert not (tmp_path / "wm" / "world_model.pt").exists()


@pytest.mark.parametrize(
    ("overrides", "named"),
    [
        (["env=NoSuch-v0"], "env='NoSuch-v0': not a registered gymnasium id"),
        (
            ["env=HumanoidStandup-v5", "quality=random"],
            "env='HumanoidStandup-v5': no behaviour snapshots",
        ),
        (["quality=medium-expert", "size=1"], "size=1: quality medium-expert collects 2 parts"),
        (["quality=mediun"], "quality='mediun': unknown quality"),
    ],
)
def test_collect_rejects_bad_requests(tmp_path, monkeypatch, capsys, overrides, named):
    args = [*overrides, f"hydra.run.dir={tmp_path}"]
    code, err = run_recipe("collect", args, monkeypatch, capsys)
    assert code == 2 and named in err, err
    assert not list(tmp_path.rglob("*.hdf5"))


def test_collect_never_overwrites_silently(tmp_path, monkeypatch, capsys):
    mine = tmp_path / "mine.hdf5"
    mine.write_bytes(b"precious")
    args = [
        "env=Hopper-v5",
        "quality=random",
        "size=10",
        f"out={mine}",
        f"hydra.run.dir={tmp_path}",
    ]
    code, err = run_recipe("collect", args, monkeypatch, capsys)
    assert code == 2 and "mine.hdf5" in err and "overwrite=true" in err, err
    assert mine.read_bytes() == b"precious"


def test_cli_error_is_one_line_exit_2_and_debug_shows_the_traceback(tmp_path, monkeypatch, capsys):
    @user_errors
    def main():
        raise ConfigError("trainer.lr", -1, "must be > 0", "trainer.lr=3e-4")

    monkeypatch.delenv("TORCHRL_MAPLE_DEBUG", raising=False)
    with pytest.raises(SystemExit) as exit_:
        main()
    assert exit_.value.code == 2
    assert capsys.readouterr().err.startswith("error: trainer.lr=-1: must be > 0. Fix: trainer")
    monkeypatch.setenv("TORCHRL_MAPLE_DEBUG", "1")
    with pytest.raises(ConfigError):
        main()
    monkeypatch.delenv("TORCHRL_MAPLE_DEBUG")
    proc = subprocess.run(  # the real command line: status 2, no traceback
        [
            sys.executable,
            str(ROOT / "recipes" / "collect.py"),
            "env=NoSuch-v0",
            f"hydra.run.dir={tmp_path}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.returncode == 2 and "NoSuch-v0" in proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr


# --------------------------------------------------------------------------- trainer runs
@pytest.fixture(scope="module")
def pendulum():
    dataset = collect_dataset("Pendulum-v1", 400, seed=0, progress=False)
    model, _ = train_world_model(
        dataset, num_members=2, num_elites=1, hidden=16, layers=1, max_epochs=1, progress=False
    )
    return dataset, model


def _trainer(pendulum, out: Path, hooks=(), context=True, **config) -> MapleTrainer:
    dataset, model = pendulum
    torch.manual_seed(0)
    loss, env = tiny_loss_and_env(dataset, model, context=context, penalty_coef=0.25)
    settings = dict(horizon=3, rollout_batch_size=20, model_pool_size=60, batch_size=8)
    settings.update({"steps_per_epoch": 5, "epochs": 3, **config})
    return MapleTrainer(
        dataset,
        env,
        loss,
        MapleConfig(**settings),
        hooks=hooks,
        output_dir=str(out),
        progress=False,
    )


class Diverge:
    """From epoch ``at`` on, a learning rate of 1e12: the losses blow up to NaN/inf."""

    def __init__(self, at: int):
        self.at = at

    def register(self, trainer):
        self.trainer = trainer
        trainer.register_op("pre_optim_steps", self)

    def __call__(self):
        if self.trainer.epoch + 1 >= self.at:
            for group in self.trainer.optimizer.param_groups:
                group["lr"] = 1e12


def test_nan_stops_training_with_a_usable_checkpoint_and_strict_json(pendulum, tmp_path):
    ckpt = tmp_path / "ckpt"
    trainer = _trainer(pendulum, tmp_path, [Checkpointing(str(ckpt), every=1), Diverge(at=2)])
    with pytest.raises(NonFiniteError, match=r"loss_\w+ became NaN or inf at update \d+") as err:
        trainer.train()
    assert "epoch 2" in str(err.value) and "checkpoint.pt (epoch 1)" in str(err.value)

    def refuse(name):
        raise AssertionError(f"non-strict JSON {name}")

    summary = json.loads((tmp_path / "summary.json").read_text(), parse_constant=refuse)
    assert summary["epochs"] == 1 and "NaN or inf" in summary["stopped"]
    fresh = _trainer(pendulum, tmp_path / "fresh")
    load_trainer(fresh, str(ckpt / "checkpoint.pt"))
    assert fresh.epoch == 1
    assert all(torch.isfinite(p).all() for p in fresh.loss.parameters())


def test_world_model_nan_is_an_error_naming_the_epoch(pendulum):
    dataset, _ = pendulum
    with pytest.raises(NonFiniteError, match=r"world-model .* became NaN or inf at epoch \d+"):
        train_world_model(dataset, num_members=2, hidden=8, layers=1, lr=1e6, progress=False)


def test_resume_is_strict_logs_and_cleans_up(pendulum, tmp_path, caplog):
    from torchrl.record.loggers import CSVLogger

    ckpt = tmp_path / "ckpt"

    class Kill:
        def register(self, trainer):
            self.trainer = trainer
            trainer.register_op("checkpoint", self)  # after Checkpointing's own op

        def __call__(self):
            if self.trainer.epoch == 3:
                raise KeyboardInterrupt

    config = {"trainer": {"lr": 3e-4, "epochs": 4}, "progress": True}

    def hooks(run_config, resume):
        logger = CSVLogger("run", log_dir=str(tmp_path / "logs"))
        return [
            Checkpointing(str(ckpt), every=2, resume=resume, config=run_config),
            LogMetrics(logger),
        ]

    with pytest.raises(KeyboardInterrupt):
        _trainer(pendulum, tmp_path, [*hooks(config, False), Kill()], epochs=4).train()
    (ckpt / ".checkpoint.pt.tmp999999999").write_bytes(b"")  # a writer killed mid-write
    changed = {**config, "trainer": {"lr": 1e-3, "epochs": 4}}
    with pytest.raises(ConfigError, match=r"trainer.lr: 0.0003 -> 0.001") as err:
        _trainer(pendulum, tmp_path, hooks(changed, True), epochs=4).train()
    assert isinstance(err.value, MapleError)
    with pytest.raises(ConfigError, match=r"lr: 0.0003 -> 0.01"):  # the trainer's own config
        _trainer(pendulum, tmp_path, hooks(config, True), epochs=4, lr=1e-2).train()
    with pytest.raises(ConfigError, match="epochs: 1 is below the checkpoint's epoch 2"):
        short = {**config, "trainer": {"lr": 3e-4, "epochs": 1}}
        _trainer(pendulum, tmp_path, hooks(short, True), epochs=1).train()
    longer = {  # allowed differences: more epochs, progress, the checkpoint cadence
        "trainer": {"lr": 3e-4, "epochs": 5, "checkpoint_every": 1},
        "progress": False,
    }
    with caplog.at_level(logging.INFO, logger="torchrl_maple.trainers.hooks"):
        summary = _trainer(pendulum, tmp_path, hooks(longer, True), epochs=5).train()
    assert "resumed from epoch 2" in caplog.text
    assert summary["epochs"] == 5 and not list(ckpt.glob(".*tmp*"))
    steps = [
        int(line.split(",")[0])
        for line in (tmp_path / "logs" / "run" / "scalars" / "train" / "loss_qvalue.csv")
        .read_text()
        .splitlines()
    ]
    assert steps == [1, 2, 3, 4, 5]  # epoch 3 ran twice, is logged once


def test_a_mopo_checkpoint_does_not_resume_a_maple_trainer(pendulum, tmp_path):
    ckpt = str(tmp_path / "ckpt")
    _trainer(pendulum, tmp_path, [Checkpointing(ckpt, every=1)], context=False, epochs=1).train()
    maple = _trainer(pendulum, tmp_path, [Checkpointing(ckpt, resume=True)], epochs=2)
    with pytest.raises(CheckpointError, match=r"checkpoint.pt: does not fit these networks"):
        maple.train()
