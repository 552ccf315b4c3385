"""Every recipe rejects a bad value of each user-facing key with one clear error, fast.

Each case runs a recipe's ``main`` on a command line with one bad key (in one driver process,
``tests/recipe_error_driver.py``, so that torch and hydra are imported once) and checks the
brief's contract: exit status 2, one ``error: <key>=<value>: <problem>. Fix: <what to write>``
line naming the key, no traceback, and within seconds (before any collection or training).
The budget tests check ``budget.updates`` / ``budget.eval_episodes`` without a budget group.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
D = "dataset.path={data}"
T5 = ["suite=table5", "runs=[{maple}]"]

# (id, recipe, args, the text the error line must start with after "error: ")
CASES = [
    # recipes/maple.py
    ("maple-budget-updates-negative", "maple", [D, "budget.updates=-5"], "budget.updates=-5"),
    ("maple-q-target-clip", "maple", [D, "algo.q_target_clip=maybe"], "algo.q_target_clip"),
    ("maple-reward-clip", "maple", [D, "algo.reward_clip=1"], "algo.reward_clip"),
    ("maple-budget-updates-nan", "maple", [D, "budget.updates=nan"], "budget.updates=nan"),
    ("maple-budget-not-multiple", "maple", [D, "budget.updates=1500"], "budget.updates=1500"),
    (
        "maple-budget-episodes-zero",
        "maple",
        [D, "budget.eval_episodes=0"],
        "budget.eval_episodes=0",
    ),
    (
        "maple-budget-conflict",
        "maple",
        [D, "budget.updates=3000", "trainer.epochs=2"],
        "trainer.epochs=2",
    ),
    ("maple-seed-str", "maple", [D, "seed=abc"], "seed='abc'"),
    ("maple-seed-negative", "maple", [D, "seed=-1"], "seed=-1"),
    ("maple-threads-zero", "maple", [D, "threads=0"], "threads=0"),
    ("maple-device", "maple", [D, "device=gpu"], "device='gpu'"),
    ("maple-device-index", "maple", [D, "device=cuda:99"], "device='cuda:99'"),
    ("maple-precision", "maple", [D, "precision=fp16"], "precision='fp16'"),
    ("maple-progress-bool", "maple", [D, "progress=maybe"], "progress='maybe'"),
    ("maple-trainer-nan", "maple", [D, "trainer.lr=nan"], "trainer.lr=nan"),
    ("maple-trainer-inf", "maple", [D, "trainer.gamma=inf"], "trainer.gamma=inf"),
    ("maple-epochs-zero", "maple", [D, "trainer.epochs=0"], "trainer.epochs=0"),
    ("maple-members-zero", "maple", [D, "world_model.num_members=0"], "world_model.num_members=0"),
    ("maple-env-id", "maple", [D, "env_id=NoSuch-v0"], "env_id='NoSuch-v0'"),
    ("maple-baseline-algo", "maple", [D, "algo=iql"], "algo='iql'"),
    ("maple-missing-file", "maple", ["dataset.path={missing}"], "{missing}"),
    ("maple-not-hdf5", "maple", ["dataset.path={bad}"], "{bad}"),
    ("maple-folder", "maple", ["dataset.path={empty}"], "dataset.path='{empty}'"),
    (
        "maple-generate-size",
        "maple",
        ["dataset.generate_env=HalfCheetah-v5", "dataset.generate_size=-3"],
        "dataset.generate_size=-3",
    ),
    ("maple-world-model-file", "maple", [D, "world_model.path={bad}"], "{bad}"),
    ("maple-logger", "maple", [D, "logger.type=bogus"], "logger='bogus'"),
    ("maple-unknown-key", "maple", [D, "dataset.pth=F"], "Could not override 'dataset.pth'"),
    ("maple-unknown-group", "maple", [D, "algo=bogus"], "In 'maple': Could not find 'algo/bogus'"),
    ("maple-bad-syntax", "maple", [D, "seed=[1,"], "no viable alternative"),
    ("offline-unknown-key", "offline", [D, "algo.hparams.bogus=3"], "Could not override 'algo."),
    ("maple-checkpoint-dir", "maple", [D, "checkpoint_dir={bad}"], "checkpoint_dir='{bad}'"),
    # recipes/offline.py
    ("offline-updates-negative", "offline", [D, "budget.updates=-5"], "budget.updates=-5"),
    ("offline-episodes-zero", "offline", [D, "budget.eval_episodes=0"], "budget.eval_episodes=0"),
    ("offline-updates-float", "offline", [D, "budget.updates=2.5"], "budget.updates=2.5"),
    ("offline-not-multiple", "offline", [D, "budget.updates=12345"], "budget.updates=12345"),
    ("offline-none-budget", "offline", [D, "budget=none"], "budget.updates=None"),
    (
        "offline-entry-zero",
        "offline",
        [D, "budget=smoke", "budget.algos.default.eval_every=0"],
        "budget.algos.default.eval_every=0",
    ),
    ("offline-seed-str", "offline", [D, "seed=abc"], "seed='abc'"),
    ("offline-threads", "offline", [D, "threads=0"], "threads=0"),
    ("offline-algo", "offline", [D, "algo=maple"], "algo='maple'"),
    ("offline-batch", "offline", [D, "batch_size=0"], "batch_size=0"),
    ("offline-eval-steps", "offline", [D, "eval_max_steps=-1"], "eval_max_steps=-1"),
    ("offline-hparam-nan", "offline", [D, "algo.hparams.expectile=nan"], "algo.hparams.expectile"),
    ("offline-hparam-list", "offline", [D, "algo.hparams.hidden=[]"], "algo.hparams.hidden=[]"),
    ("offline-hparam-bool", "offline", [D, "algo.hparams.actor_cosine_schedule=2"], "algo.hparams"),
    ("offline-env-id", "offline", [D, "env_id=NoSuch-v0"], "env_id='NoSuch-v0'"),
    ("offline-hparam-lr", "offline", [D, "algo.hparams.actor_lr=0"], "algo.hparams.actor_lr=0"),
    ("offline-env-mismatch", "offline", [D, "env_id=Hopper-v5"], "{data} [observations]"),
    ("offline-mismatch-bool", "offline", [D, "allow_env_mismatch=2"], "allow_env_mismatch=2"),
    # recipes/evaluate.py
    ("eval-no-run", "evaluate", ["run_dir=null"], "run_dir=None"),
    ("eval-missing-run", "evaluate", ["run_dir={missing}"], "run_dir='{missing}'"),
    ("eval-no-checkpoint", "evaluate", ["run_dir={empty}"], "run_dir='{empty}'"),
    ("eval-not-checkpoint", "evaluate", ["run_dir={bad}"], "run_dir='{bad}'"),
    ("eval-perturb-factor", "evaluate", ["run_dir={run}", "perturb=gravity:abc"], "perturb="),
    ("eval-perturb-field", "evaluate", ["run_dir={run}", "perturb=wind:2"], "perturb='wind:2'"),
    ("eval-perturb-negative", "evaluate", ["run_dir={run}", "perturb=mass:-1"], "perturb="),
    ("eval-episodes", "evaluate", ["run_dir={run}", "episodes=0"], "episodes=0"),
    ("eval-max-steps", "evaluate", ["run_dir={run}", "max_steps=0"], "max_steps=0"),
    ("eval-seed", "evaluate", ["run_dir={run}", "seed=-1"], "seed=-1"),
    ("eval-env", "evaluate", ["run_dir={run}", "env_id=NoSuch-v0"], "env_id='NoSuch-v0'"),
    ("eval-suite", "evaluate", ["suite=bogus"], "suite='bogus'"),
    ("eval-suite-no-runs", "evaluate", ["suite=table5"], "runs=[]"),
    ("eval-merge-missing", "evaluate", [*T5, "merge={missing}"], "{missing}: no such file"),
    ("eval-merge-not-json", "evaluate", [*T5, "merge={bad}"], "{bad}: not a JSON file"),
    ("eval-merge-rows", "evaluate", [*T5, "merge={table_bad}"], "{table_bad}: rows[0] lacks"),
    ("eval-merge-episodes", "evaluate", [*T5, "merge={table}", "episodes=3"], "episodes=3"),
    ("eval-env-size", "evaluate", ["run_dir={maple}", "env_id=Hopper-v5"], "env_id='Hopper-v5'"),
    ("eval-env-discrete", "evaluate", ["run_dir={maple}", "env_id=CartPole-v1"], "env_id="),
    ("eval-world-model", "evaluate", ["run_dir={maple}/world_model.pt"], "run_dir="),
    ("eval-deterministic", "evaluate", ["run_dir={run}", "deterministic=maybe"], "deterministic="),
    # recipes/hidden_states.py
    ("hidden-no-run", "hidden_states", ["run_dir=null"], "run_dir=None"),
    ("hidden-no-checkpoint", "hidden_states", ["run_dir={empty}"], "run_dir='{empty}'"),
    ("hidden-num-states", "hidden_states", ["run_dir={run}", "num_states=0"], "num_states=0"),
    ("hidden-members", "hidden_states", ["run_dir={run}", "members=0"], "members=0"),
    ("hidden-horizon", "hidden_states", ["run_dir={run}", "horizon=0"], "horizon=0"),
    ("hidden-pca-empty", "hidden_states", ["run_dir={run}", "pca_steps=[]"], "pca_steps=[]"),
    ("hidden-pca-range", "hidden_states", ["run_dir={run}", "pca_steps=[11]"], "pca_steps=[11]"),
    ("hidden-start", "hidden_states", ["run_dir={run}", "start_hidden=foo"], "start_hidden='foo'"),
    ("hidden-out-file", "hidden_states", ["run_dir={run}", "out={bad}"], "out='{bad}'"),
    ("hidden-data-env", "hidden_states", ["run_dir={maple}", "dataset_path={hopper}"], "{hopper}"),
    (
        "hidden-dataset",
        "hidden_states",
        ["run_dir={run}", "dataset_path={missing}"],
        "dataset_path=",
    ),
    # recipes/collect.py
    ("collect-env", "collect", ["env=NoSuch-v0"], "env='NoSuch-v0'"),
    ("collect-quality", "collect", ["quality=bogus"], "quality='bogus'"),
    ("collect-size-zero", "collect", ["size=0"], "size=0"),
    ("collect-size-str", "collect", ["size=abc"], "size='abc'"),
    ("collect-seed", "collect", ["seed=-1"], "seed=-1"),
    ("collect-suite", "collect", ["suite=bogus"], "suite='bogus'"),
    ("collect-suite-envs", "collect", ["suite=mujoco", "suite_envs=[]"], "suite_envs=[]"),
    ("collect-snapshots", "collect", ["snapshot_root={missing}"], "snapshot_root="),
    ("collect-overwrite", "collect", ["out={data}"], "out='{data}'"),
    ("collect-out-folder", "collect", ["out={empty}"], "out='{empty}'"),
    # recipes/train_world_model.py
    ("twm-members", "train_world_model", [D, "world_model.num_members=0"], "world_model.num_"),
    ("twm-lr", "train_world_model", [D, "world_model.lr=nan"], "world_model.lr=nan"),
    ("twm-seed", "train_world_model", [D, "seed=-1"], "seed=-1"),
    ("twm-device", "train_world_model", [D, "device=gpu"], "device='gpu'"),
    ("twm-precision", "train_world_model", [D, "precision=fp16"], "precision='fp16'"),
    ("twm-wm-precision", "train_world_model", [D, "world_model.precision=x"], "world_model.prec"),
    ("twm-not-hdf5", "train_world_model", ["dataset.path={bad}"], "{bad}"),
    (
        "twm-resume-done",
        "train_world_model",
        [D, "resume=true", "hydra.run.dir={maple}"],
        "resume=True: {maple} holds",
    ),
    # recipes/behavior.py
    ("behavior-env", "behavior", ["env=NoSuch-v0"], "env='NoSuch-v0'"),
    ("behavior-discrete", "behavior", ["env=CartPole-v1"], "env='CartPole-v1'"),
    ("behavior-steps", "behavior", ["sac.total_steps=0"], "sac.total_steps=0"),
    ("behavior-lr", "behavior", ["sac.lr=nan"], "sac.lr=nan"),
    ("behavior-hidden", "behavior", ["sac.hidden=[]"], "sac.hidden=[]"),
    ("behavior-seed", "behavior", ["seed=-1"], "seed=-1"),
    ("behavior-run-dir-file", "behavior", ["run_dir={bad}"], "run_dir='{bad}'"),
    ("behavior-target", "behavior", ["medium_target=nan"], "medium_target=nan"),
    ("behavior-run-dir", "behavior", ["train=false", "run_dir={missing}"], "run_dir="),
    # recipes/treasure.py
    ("treasure-seed", "treasure", ["seed=-1"], "seed=-1"),
    ("treasure-probs-len", "treasure", ["world_probs=[0.5,0.5]"], "world_probs=[0.5, 0.5]"),
    ("treasure-probs-neg", "treasure", ["world_probs=[1,-1,1]"], "world_probs=-1"),
    ("treasure-horizon", "treasure", ["env.horizon=0"], "env.horizon=0"),
    ("treasure-reward", "treasure", ["env.ghost_reward=abc"], "env.ghost_reward='abc'"),
    ("treasure-envs", "treasure", ["ppo.num_envs=0"], "ppo.num_envs=0"),
    ("treasure-lr", "treasure", ["ppo.lr=nan"], "ppo.lr=nan"),
    ("treasure-minibatches", "treasure", ["ppo.minibatches=1000"], "ppo.minibatches=1000"),
    ("treasure-iterations", "treasure", ["adaptable.iterations=0"], "adaptable.iterations=0"),
    ("treasure-cells", "treasure", ["adaptable.num_cells=[]"], "adaptable.num_cells=[]"),
    ("treasure-eval", "treasure", ["eval.every=0"], "eval.every=0"),
    ("treasure-clip", "treasure", ["ppo.clip_epsilon=-5"], "ppo.clip_epsilon=-5"),
    ("treasure-penalty", "treasure", ["conservative.unknown_penalty=-1"], "conservative.unknown"),
    # recipes/demo.py
    ("demo-epochs", "demo", ["epochs=0", "out={empty}"], "epochs=0"),
    ("demo-size", "demo", ["size=-1", "out={empty}"], "size=-1"),
    ("demo-size-small", "demo", ["size=3", "out={empty}"], "size: dataset too small"),
    ("demo-members", "demo", ["members=0", "out={empty}"], "members=0"),
    ("demo-seed", "demo", ["seed=-1", "out={empty}"], "seed=-1"),
    ("demo-out-file", "demo", ["out={bad}"], "out='{bad}'"),
    ("demo-env", "demo", ["env=NoSuch-v0", "out={empty}"], "env='NoSuch-v0'"),
    ("demo-algos", "demo", ["algos=[sac]", "out={empty}"], "algos=['sac']"),
]


def _maple_smoke(run_dir: Path, *overrides: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "recipes" / "maple.py"), "+experiment=smoke"]
    cmd += [*overrides, "progress=false", f"hydra.run.dir={run_dir}"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)


@pytest.fixture(scope="module")
def maple_run(tmp_path_factory):
    """A MAPLE smoke run made with ``budget.updates=30 budget.eval_episodes=2`` (no group)."""
    run_dir = tmp_path_factory.mktemp("maple_run")
    proc = _maple_smoke(run_dir, "budget.updates=30", "budget.eval_episodes=2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run_dir


@pytest.fixture(scope="module")
def results(tmp_path_factory, maple_run):
    from torchrl_maple.data import collect_dataset

    tmp = tmp_path_factory.mktemp("recipe_errors")
    paths = {
        "data": tmp / "hc.hdf5",
        "hopper": tmp / "hopper.hdf5",
        "bad": tmp / "not_hdf5.hdf5",
        "missing": tmp / "missing.hdf5",
        "empty": tmp / "empty_run",
        "run": tmp / "run",
        "maple": maple_run,
        "table": tmp / "table5.json",
        "table_bad": tmp / "table5_bad.json",
    }
    collect_dataset("HalfCheetah-v5", 200, seed=0, path=paths["data"], progress=False)
    collect_dataset("Hopper-v5", 200, seed=0, path=paths["hopper"], progress=False)
    paths["bad"].write_text("not an HDF5 file\n")
    paths["empty"].mkdir()
    row = dict(run_dir="gone", algo="cql", label="CQL", family="hopper", field=None, factor=None)
    row.update(normalized_score=1.0, episodes=10)
    paths["table"].write_text(json.dumps({"rows": [row]}))
    paths["table_bad"].write_text(json.dumps({"rows": [{"run_dir": "gone"}]}))
    (paths["run"] / "checkpoints").mkdir(parents=True)
    (paths["run"] / "checkpoints" / "checkpoint.pt").write_text("a checkpoint is read last\n")
    fill = {k: str(v) for k, v in paths.items()}
    cases = [(cid, name, [a.format(**fill) for a in args]) for cid, name, args, _ in CASES]
    (tmp / "cases.json").write_text(json.dumps(cases))
    cmd = [sys.executable, str(ROOT / "tests" / "recipe_error_driver.py")]
    cmd += [str(tmp / "cases.json"), str(tmp / "out.json")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((tmp / "out.json").read_text()), fill


@pytest.mark.parametrize(("case_id", "expected"), [(c[0], c[3]) for c in CASES])
def test_bad_input_is_one_clear_error(results, case_id, expected):
    out, fill = results
    r = out[case_id]
    lines = [line for line in r["stderr"].splitlines() if line.startswith("error: ")]
    assert r["code"] == 2, (r["code"], r["stderr"])
    assert "Traceback" not in r["stderr"], r["stderr"]
    assert len(lines) == 1, r["stderr"]
    assert lines[0].startswith("error: " + expected.format(**fill)), lines[0]
    assert "Fix: " in lines[0], lines[0]
    assert not r["wrote"], r  # refused before any work: no dataset, checkpoint or summary


# --------------------------------------------------------------------------- budgets
def _compose(config: str, *overrides: str):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
        return compose(config, overrides=list(overrides))


def _apply(*overrides: str):
    """The maple config as hydra composes it (the budget's ``budget_algo`` file, then the
    command line), checked by the recipe's budget check."""
    from torchrl_maple.cli import check_budget_run

    cfg = _compose("maple", *overrides)
    check_budget_run(cfg, list(overrides))
    return cfg


def test_maple_without_a_budget_keeps_the_trainer_config():
    cfg = _apply("trainer.epochs=7", "trainer.eval_episodes=4")
    assert cfg.budget.name is None
    assert (cfg.trainer.epochs, cfg.trainer.steps_per_epoch) == (7, 1000)
    assert (cfg.trainer.eval_every, cfg.trainer.eval_episodes) == (1, 4)


def test_budget_updates_and_episodes_without_a_budget_group():
    """``budget.updates=5000``: 5 epochs of the trainer's 1000 steps; 1500 with 500 steps per
    epoch: 3 epochs; fewer updates than one epoch: one epoch of them."""
    cfg = _apply("budget.updates=5000", "budget.eval_episodes=3")
    assert (cfg.trainer.epochs, cfg.trainer.steps_per_epoch) == (5, 1000)
    assert (cfg.trainer.eval_episodes, cfg.trainer.eval_every) == (3, 1)
    cfg = _apply("budget.updates=1500", "trainer.steps_per_epoch=500", "trainer.eval_every=2")
    assert (cfg.trainer.epochs, cfg.trainer.steps_per_epoch, cfg.trainer.eval_every) == (3, 500, 2)
    cfg = _apply("budget.updates=40")
    assert (cfg.trainer.epochs, cfg.trainer.steps_per_epoch) == (1, 40)


def test_a_budget_group_divides_by_the_given_steps_per_epoch():
    """``budget=cpu`` (40,000 updates of 1000 steps) with ``trainer.steps_per_epoch=500``: 80
    epochs, so that the run still makes the budget's updates."""
    cfg = _apply("budget=cpu", "trainer.steps_per_epoch=500")
    assert (cfg.trainer.epochs, cfg.trainer.steps_per_epoch) == (80, 500)
    cfg = _apply("budget=cpu", "trainer.eval_episodes=2")  # no conflict: the group sets 10
    assert (cfg.trainer.epochs, cfg.trainer.eval_episodes) == (40, 2)


def test_resolve_budget_errors_name_the_key():
    from torchrl_maple.baselines import resolve_budget
    from torchrl_maple.errors import ConfigError

    cpu = {"name": "cpu", "algos": {"default": {"updates": 100, "eval_every": 50}}}
    with pytest.raises(ConfigError, match=r"budget\.updates=0: must be an integer >= 1"):
        resolve_budget({**cpu, "updates": 0}, "iql")
    with pytest.raises(ConfigError, match=r"budget\.algos\.default\.eval_every=-1"):
        resolve_budget({"algos": {"default": {"updates": 10, "eval_every": -1}}}, "bc")
    with pytest.raises(ConfigError, match=r"budget\.updates=None: budget=none sets no gradient"):
        resolve_budget({"name": None, "updates": None, "algos": {}}, "bc")
    assert resolve_budget({"updates": 30, "algos": {}}, "bc")["eval_every"] == 30
    assert resolve_budget({**cpu, "updates": 20}, "iql")["eval_every"] == 20


def test_maple_runs_budget_updates_without_a_budget_group(maple_run):
    """``+experiment=smoke budget.updates=30``: 3 epochs of the smoke trainer's 10 steps,
    evaluated after each, with ``budget.eval_episodes=2`` episodes."""
    s = json.loads((maple_run / "summary.json").read_text())
    assert (s["epochs"], s["updates"], s["config"]["steps_per_epoch"]) == (3, 30, 10)
    assert [p["updates"] for p in s["curve"]] == [10, 20, 30]
    assert s["resolved_config"]["trainer"]["eval_episodes"] == 2 and s["budget"] is None


FUZZ_BASE = {
    "maple": [D],
    "offline": [D],
    "train_world_model": [D],
    "evaluate": ["run_dir={maple}"],
    "hidden_states": ["run_dir={maple}"],
    "collect": ["out={empty}/c.hdf5"],
    "behavior": ["run_dir={empty}/behavior"],
    "treasure": [],
    "demo": ["out={empty}/demo"],
}
FUZZ_SKIP = ("logger.", "name", "task", "runs", "suite_envs")
"""The logger group, names, and lists read only with a suite."""


def _fuzz_cases(fill: dict) -> list:
    """``key=abc`` for every numeric, boolean or list key of every recipe, ``key=nan`` for
    every numeric one: each must be rejected."""
    from torchrl_maple.checkpoint import flatten_config

    cases = []
    for name, base in FUZZ_BASE.items():
        args = [a.format(**fill) for a in base]
        flat = flatten_config(OmegaConf.to_container(_compose(name, *args), resolve=False))
        for key, value in flat.items():
            if key.startswith(FUZZ_SKIP) or value is None or isinstance(value, (str, dict)):
                continue
            numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
            for bad in ("abc", "nan") if numeric else ("abc",):
                cases.append([f"{name}:{key}={bad}", name, [*args, f"{key}={bad}"]])
    return cases


@pytest.mark.slow
def test_every_key_of_every_recipe_rejects_garbage(results, tmp_path):
    """~300 cases (80 s): no key of any recipe lets ``abc`` or ``nan`` through to real work."""
    _, fill = results
    cases = _fuzz_cases(fill)
    assert len(cases) > 200
    (tmp_path / "cases.json").write_text(json.dumps(cases))
    cmd = [sys.executable, str(ROOT / "tests" / "recipe_error_driver.py")]
    cmd += [str(tmp_path / "cases.json"), str(tmp_path / "out.json")]
    env = {**os.environ, "RECIPE_DRIVER_LIMIT": "10"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads((tmp_path / "out.json").read_text())
    bad = {k: r for k, r in out.items() if r["code"] != 2 or "Fix: " not in r["stderr"]}
    assert not bad, {k: (r["code"], r["stderr"][-300:]) for k, r in list(bad.items())[:5]}
