"""Ranges, resume, stopped runs and explicit overrides of the recipes (issue 33, items 4, 6, 7):
every number has the range the code can run (upper bounds too), refused at start-up with one
line; perturbed env ids are exact; a baseline resume is strict; a stopped run says so."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_reliability_runs import run_recipe

from torchrl_maple.baselines.budget import check_count
from torchrl_maple.configs import MapleTrainerConfig, WorldModelTrainingConfig
from torchrl_maple.configs.run import check_seed
from torchrl_maple.envs.perturb import (
    PerturbationError,
    make_perturbed_env,
    parse_perturbation,
    perturbation_name,
    register_perturbed_env,
)
from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import positive_int

ROOT = Path(__file__).resolve().parents[1]


def _one_line(code: int, err: str, *named: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err and sum(x.startswith("error:") for x in err.splitlines()) == 1
    for text in named:
        assert text in err, err


@pytest.mark.parametrize(
    ("check", "value", "named"),
    [
        (lambda v: MapleTrainerConfig(batch_size=v), 70_000, "trainer.batch_size=70000"),
        (lambda v: MapleTrainerConfig(eval_episodes=v), 5000, "[1, 1000]"),
        (lambda v: WorldModelTrainingConfig(num_members=v), 10**6, "num_members"),
        (lambda v: check_count("budget.algos.default.batch_size", v), 1e9, "[1, 65536]"),
        (lambda v: check_seed("seed", v), 2**32, "seed=4294967296"),
        (lambda v: positive_int("threads", v), 10**5, "threads=100000"),
    ],
)
def test_counts_have_upper_bounds(check, value, named):
    with pytest.raises(ConfigError) as err:
        check(value)
    assert named in str(err.value) and "Fix:" in str(err.value)


def test_the_bounds_leave_the_papers_settings_alone():
    MapleTrainerConfig(batch_size=256, rollout_batch_size=50_000, eval_episodes=10)
    WorldModelTrainingConfig(num_members=200, batch_size=256)
    check_seed("seed", 2**32 - 1)
    assert check_count("budget.updates", 1e6) == 1_000_000  # updates have no upper bound


@pytest.mark.parametrize("spec", ["gravity:1e9", "mass:0.001", "friction:101", "gravity:1e-300"])
def test_a_perturbation_outside_the_range_is_refused_with_the_range(spec):
    with pytest.raises(PerturbationError, match=r"must be in \[0.01, 100.0\]"):
        parse_perturbation(spec)


def test_perturbed_env_ids_are_exact():
    near = 0.5000001
    first = register_perturbed_env("HalfCheetah-v5", "gravity:0.5")
    second = register_perturbed_env("HalfCheetah-v5", f"gravity:{near}")
    assert first == "torchrl_maple/HalfCheetah-gravity0.5-v5" and second != first
    assert perturbation_name({"gravity": near}) == "gravity0.5000001"
    assert perturbation_name({"mass": 2}) == "mass2" and perturbation_name(None) == "original"
    import gymnasium as gym

    base = make_perturbed_env("HalfCheetah-v5")
    g0 = float(base.unwrapped.model.opt.gravity[2])
    base.close()
    for env_id, factor in ((first, 0.5), (second, near), (first, 0.5)):
        env = gym.make(env_id)
        assert float(env.unwrapped.model.opt.gravity[2]) == pytest.approx(g0 * factor, abs=0)
        env.close()
    third = register_perturbed_env("HalfCheetah-v5", {"gravity": 1 / 3})
    assert third.endswith(f"gravity{1 / 3!r}-v5") and gym.spec(third).kwargs["perturb"] == {
        "gravity": 1 / 3
    }


def test_report_reps_outside_its_range_is_one_line(tmp_path):
    (tmp_path / "t" / "bc" / "seed_0").mkdir(parents=True)
    summary = {"task": "t", "algo": "bc", "seed": 0, "last_normalized_score": 1.0}
    (tmp_path / "t" / "bc" / "seed_0" / "summary.json").write_text(json.dumps(summary))
    for reps in ("0", "-3", "1000000000"):
        proc = subprocess.run(
            [sys.executable, "-m", "torchrl_maple.report", str(tmp_path), "--reps", reps],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        assert proc.returncode == 2 and f"error: reps={reps}" in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr
        assert not (tmp_path / "report").exists()


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("batch_size=1000000000", "batch_size=1000000000: must be an integer in [1, 65536]"),
        ("budget.algos.default.batch_size=1e9", "budget.algos.default.batch_size=1000000000.0"),
        ("seed=99999999999", "seed=99999999999"),
        ("budget.eval_episodes=100000", "budget.eval_episodes=100000"),
    ],
)
def test_offline_refuses_out_of_range_numbers_before_the_dataset_is_read(
    tmp_path, monkeypatch, capsys, override, named
):
    missing = tmp_path / "not-read.hdf5"  # never opened: the error names the setting
    args = ["algo=bc", f"dataset.path={missing}", f"hydra.run.dir={tmp_path}", "budget=smoke"]
    code, err = run_recipe("offline", [*args, override], monkeypatch, capsys)
    _one_line(code, err, named)
    assert "not-read.hdf5" not in err


def test_maple_refuses_a_huge_batch_and_a_resume_with_nothing_to_resume(
    tmp_path, monkeypatch, capsys
):
    missing = tmp_path / "not-read.hdf5"
    args = ["+experiment=smoke", "progress=false", f"dataset.path={missing}"]
    code, err = run_recipe(
        "maple",
        [*args, f"hydra.run.dir={tmp_path}", "trainer.batch_size=1000000000"],
        monkeypatch,
        capsys,
    )
    _one_line(code, err, "trainer.batch_size=1000000000")
    code, err = run_recipe(
        "maple", [*args, f"hydra.run.dir={tmp_path / 'empty'}", "resume=true"], monkeypatch, capsys
    )
    _one_line(code, err, "resume=True: nothing to resume in", "drop resume=true")


@pytest.fixture(scope="module")
def bc_run(tmp_path_factory):
    """One finished BC smoke run (400 collected HalfCheetah steps, 20 updates)."""
    run = tmp_path_factory.mktemp("bc") / "run"
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / "offline.py"),
        "algo=bc",
        "dataset=smoke",
        "dataset.generate_size=400",
        "budget=smoke",
        "budget.updates=20",
        "progress=false",
        f"hydra.run.dir={run}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run, next(run.glob("*.hdf5"))


def _offline(run, data, *extra):
    return [
        "algo=bc",
        f"dataset.path={data}",
        "budget=smoke",
        "budget.updates=20",
        "progress=false",
        f"hydra.run.dir={run}",
        *extra,
    ]


def test_a_baseline_summary_records_status_and_protocol(bc_run):
    run, _ = bc_run
    s = json.loads((run / "summary.json").read_text())
    assert s["status"] == "finished" and s["algo"] == "bc" and s["budget"] == "smoke"
    assert s["protocol"] == {"seed": 10_000, "episodes": 1, "max_steps": 200, "deterministic": True}


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["seed=3"], "seed: 0 -> 3"),
        (["algo.hparams.actor_lr=0.5"], "algo.hparams.actor_lr"),
        (["budget.updates=40"], "budget.updates: 20 -> 40"),
    ],
)
def test_a_baseline_resume_with_another_config_is_refused_naming_the_keys(
    bc_run, monkeypatch, capsys, extra, named
):
    run, data = bc_run
    before = (run / "summary.json").read_text()
    args = _offline(
        run,
        data,
        "resume=true",
        "dataset.generate_env=HalfCheetah-v5",
        "dataset.generate_size=400",
        *extra,
    )
    code, err = run_recipe("offline", args, monkeypatch, capsys)
    _one_line(code, err, "resume=True: the config differs", named)
    assert (run / "summary.json").read_text() == before  # the run is not relabelled


def test_a_baseline_resume_of_another_dataset_or_without_a_checkpoint_is_refused(
    bc_run, tmp_path, monkeypatch, capsys
):
    run, data = bc_run
    copy = tmp_path / "copy.hdf5"
    copy.write_bytes(data.read_bytes())
    code, err = run_recipe("offline", _offline(run, copy, "resume=true"), monkeypatch, capsys)
    _one_line(code, err, "dataset.path")
    empty = tmp_path / "empty"
    code, err = run_recipe("offline", _offline(empty, data, "resume=true"), monkeypatch, capsys)
    _one_line(code, err, "nothing to resume in", "checkpoint.pt")
    assert not (empty / "summary.json").exists()


def test_an_explicit_env_id_that_does_not_fit_the_data_is_one_clear_error(
    bc_run, tmp_path, monkeypatch, capsys
):
    _, data = bc_run  # HalfCheetah data: same shapes as Walker2d, other metadata
    for override in ("dataset.env_id=Walker2d-v5", "env_id=Walker2d-v5"):
        out = tmp_path / override.split("=")[0]
        code, err = run_recipe("offline", _offline(out, data, override), monkeypatch, capsys)
        _one_line(code, err, "Walker2d-v5", "HalfCheetah-v5")
        assert not (out / "summary.json").exists()
    code, err = run_recipe(
        "offline",
        _offline(tmp_path / "hop", data, "dataset.env_id=Hopper-v5"),
        monkeypatch,
        capsys,
    )
    _one_line(code, err, "Hopper-v5")  # other shapes: refused by dimension


def test_a_baseline_that_stops_writes_a_stopped_summary(bc_run, tmp_path, monkeypatch, capsys):
    from torchrl_maple.baselines import BaselineTrainer
    from torchrl_maple.errors import NonFiniteError

    def diverge(self):
        raise NonFiniteError("loss_actor became NaN or inf at update 3")

    monkeypatch.setattr(BaselineTrainer, "train", diverge)
    _, data = bc_run
    out = tmp_path / "nan"
    code, err = run_recipe("offline", _offline(out, data), monkeypatch, capsys)
    _one_line(code, err, "loss_actor became NaN")
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "stopped" and s["reason"].startswith("NonFiniteError: loss_actor")
    assert (s["task"], s["algo"], s["seed"], s["budget"]) == (
        "halfcheetah-random",
        "bc",
        0,
        "smoke",
    )
    from torchrl_maple.summaries import summary_finished

    assert not summary_finished(out / "summary.json")


def test_a_maple_run_that_stops_writes_a_stopped_summary_and_honours_dataset_env_id(
    halfcheetah_5k, tmp_path, monkeypatch, capsys
):
    import torchrl_maple.cli as cli
    from torchrl_maple.errors import NonFiniteError

    path, _ = halfcheetah_5k
    args = ["+experiment=smoke", "progress=false", f"dataset.path={path}"]
    code, err = run_recipe(
        "maple",
        [*args, "dataset.env_id=Walker2d-v5", f"hydra.run.dir={tmp_path / 'w'}"],
        monkeypatch,
        capsys,
    )
    _one_line(code, err, "Walker2d-v5", "HalfCheetah-v5")

    def diverge(*args, **kwargs):
        raise NonFiniteError("holdout loss became NaN or inf at epoch 2")

    monkeypatch.setattr(cli, "make_world_model", diverge)
    out = tmp_path / "nan"
    code, err = run_recipe("maple", [*args, f"hydra.run.dir={out}"], monkeypatch, capsys)
    _one_line(code, err, "holdout loss became NaN")
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "stopped" and "holdout loss" in s["reason"]
    assert s["algo"] == "maple" and s["seed"] == 0 and s["protocol"]["deterministic"] is True
