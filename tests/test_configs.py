"""The typed configs of a MAPLE/MOPO run (``torchrl_maple.configs``): TorchRL ``ConfigBase``
dataclasses that check their own values once with the recipes' keys, registered in hydra's
``ConfigStore`` apart from the recipes' YAML groups, and the one builder of a trainer (the
README's example runs through it at a tiny size)."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from torchrl.trainers.algorithms.configs.common import ConfigBase

from torchrl_maple.configs import (
    MapleTrainerConfig,
    ModelEnvConfig,
    RunSettings,
    SequenceSACLossConfig,
    WorldModelTrainingConfig,
    build_maple_trainer,
    maple_configs,
    register_configs,
)
from torchrl_maple.errors import ConfigError, DatasetError, UnknownNameError

ROOT = Path(__file__).resolve().parents[1]
PARTS = (
    MapleTrainerConfig,
    ModelEnvConfig,
    RunSettings,
    SequenceSACLossConfig,
    WorldModelTrainingConfig,
)


@pytest.mark.parametrize("part", PARTS)
def test_each_config_is_a_torchrl_config_with_a_target(part):
    assert issubclass(part, ConfigBase) and dataclasses.is_dataclass(part)
    cfg = part()  # the defaults are valid
    assert cfg._target_.startswith("torchrl_maple.configs.")
    assert "_target_" not in cfg.to_dict()


@pytest.mark.parametrize(
    ("part", "values", "message"),
    [
        (MapleTrainerConfig, {"batch_size": 0}, "trainer.batch_size=0: must be an integer"),
        (MapleTrainerConfig, {"eval_max_steps": 0}, "trainer.eval_max_steps=0"),
        (MapleTrainerConfig, {"tau": 0.0}, "trainer.tau=0.0: must be in (0.0, 1.0]"),
        (SequenceSACLossConfig, {"gamma": float("inf")}, "trainer.gamma=inf: must be a finite"),
        (SequenceSACLossConfig, {"alpha_init": 0}, "trainer.alpha_init=0"),
        (SequenceSACLossConfig, {"hidden_size": 0}, "algo.hidden_size=0"),
        (SequenceSACLossConfig, {"actor_hidden": []}, "algo.actor_hidden=[]"),
        (SequenceSACLossConfig, {"context": "maybe"}, "algo.context='maybe': must be true"),
        (SequenceSACLossConfig, {"log_std_head": "wide"}, "log_std_head='wide'"),
        (ModelEnvConfig, {"horizon": 0}, "algo.horizon=0: must be an integer"),
        (ModelEnvConfig, {"penalty_coef": -1.0}, "algo.penalty_coef=-1.0"),
        (ModelEnvConfig, {"penalty_over": "some"}, "algo.penalty_over='some': unknown"),
        (ModelEnvConfig, {"q_target_clip": 1}, "algo.q_target_clip=1: must be true or false"),
        (WorldModelTrainingConfig, {"max_seconds": 0}, "world_model.max_seconds=0"),
        (WorldModelTrainingConfig, {"precision": "fp16"}, "world_model.precision='fp16'"),
        (RunSettings, {"seed": -1}, "seed=-1: must be an integer in [0, 4294967295]"),
        (RunSettings, {"device": "gpu"}, "device='gpu': not a torch device"),
        (RunSettings, {"progress": "yes"}, "progress='yes': must be true or false"),
    ],
)
def test_a_bad_value_is_one_config_error_naming_the_recipe_key(part, values, message):
    with pytest.raises(ConfigError) as err:
        part(**values)
    assert str(err.value).startswith(message) and "Fix:" in str(err.value)


def test_from_config_reads_each_field_from_its_section_and_renames_sections():
    plain = {
        "seed": 3,
        "trainer": {"gamma": 0.9, "batch_size": 8, "unknown": 1},
        "algo": {"horizon": 7, "penalty_coef": 1.5, "context": False, "hidden_size": None},
        "world_model": {"num_members": 3, "num_elites": 2},
    }
    parts = maple_configs(plain)
    assert parts.settings.seed == 3 and parts.trainer.batch_size == 8
    assert parts.loss.gamma == 0.9 and parts.loss.context is False
    assert (parts.model_env.horizon, parts.model_env.penalty_coef) == (7, 1.5)
    assert parts.world_model.num_elites == 2
    prefixes = {"trainer": "budget.algos.mopo.trainer"}
    with pytest.raises(ConfigError, match=r"^budget\.algos\.mopo\.trainer\.gamma=2"):
        SequenceSACLossConfig.from_config({"trainer": {"gamma": 2}}, prefixes)
    with pytest.raises(ConfigError, match=r"^algo\.hidden_size=0"):  # other sections keep theirs
        SequenceSACLossConfig.from_config({"algo": {"hidden_size": 0}}, prefixes)


def test_the_termination_rule_falls_back_to_the_env():
    assert ModelEnvConfig().check_termination("Hopper-v5") == "Hopper-v5"
    assert ModelEnvConfig(termination="none").check_termination("Hopper-v5") == "none"
    with pytest.raises(UnknownNameError, match=r"^env_id='HumanoidStandup-v5'.*algo\.termination"):
        ModelEnvConfig().check_termination("HumanoidStandup-v5")


def test_the_world_model_config_checks_the_dataset_size_unless_it_loads_a_file():
    with pytest.raises(DatasetError, match="dataset too small"):
        WorldModelTrainingConfig().check_dataset(4)
    WorldModelTrainingConfig(path="model.pt").check_dataset(4)


def test_registered_in_the_config_store_apart_from_the_recipes_groups():
    """Ours under ``maple_schema``; TorchRL's own (``env``, ``logger/csv``) do not stay in the
    store, so the recipes' ``logger/csv.yaml`` and their ``env=`` keys compose as before."""
    from hydra import compose, initialize_config_dir
    from hydra.core.config_store import ConfigStore

    import torchrl_maple.cli  # noqa: F401  (registers the budgets' resolvers, as the recipes do)

    register_configs()
    repo = ConfigStore.instance().repo
    assert {f"{n}.yaml" for n in ("trainer", "loss", "model_env", "world_model", "run")} <= set(
        repo["maple_schema"]
    )
    yaml_groups = {p.name for p in (ROOT / "recipes" / "config").iterdir() if p.is_dir()}
    assert "maple_schema" not in yaml_groups and "env" not in repo
    assert "csv.yaml" not in repo.get("logger", {})
    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
        cfg = compose("maple", overrides=["logger=csv"])
        assert maple_configs(dict(cfg_plain(cfg))).trainer.epochs == cfg.trainer.epochs
        collect = compose("collect", overrides=["env=Hopper-v5"])  # a key, not a group
        assert collect.env == "Hopper-v5"


def cfg_plain(cfg) -> dict:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(cfg, resolve=True)


@pytest.fixture(scope="module")
def pendulum():
    from torchrl_maple.data import collect_dataset
    from torchrl_maple.world_model import GaussianEnsemble

    data = collect_dataset("Pendulum-v1", 300, seed=0, progress=False)
    model = GaussianEnsemble(3, 1, num_members=3, hidden=16, layers=2, stats=data.stats)
    return data, model


TINY = dict(
    rollout_batch_size=20,
    model_pool_size=100,
    batch_size=8,
    steps_per_epoch=2,
    epochs=1,
    eval_episodes=1,
    eval_max_steps=5,
)
TINY_LOSS = dict(hidden_size=8, context_dim=4, actor_hidden=[16], critic_hidden=[16])


def test_lambda_is_given_once_and_the_clips_follow_it(pendulum):
    """The model env's lambda reaches the env, the TD-target clip and the reward clip; H goes
    to the trainer from the model env's config."""
    from torchrl_maple.objectives import penalized_reward_bounds, q_target_bounds

    data, model = pendulum
    env_cfg = ModelEnvConfig(horizon=3, penalty_coef=2.0, penalty_clip=5.0, termination="none")
    loss_cfg = SequenceSACLossConfig(**TINY_LOSS, gamma=0.9)
    trainer = build_maple_trainer(
        data,
        model,
        "Pendulum-v1",
        model_env=env_cfg,
        loss=loss_cfg,
        trainer=MapleTrainerConfig(**TINY),
        settings=RunSettings(progress=False),
    )
    rewards = data.data["next", "reward"]
    assert trainer.model_env.penalty_coef == 2.0 and trainer.config.horizon == 3
    assert trainer.loss.q_target_bounds == pytest.approx(q_target_bounds(rewards, 0.9, 2.0, 5.0))
    assert trainer.model_env.reward_bounds == pytest.approx(
        penalized_reward_bounds(rewards, 2.0, 5.0)
    )
    assert not hasattr(trainer.config, "gamma")  # the discount is the loss's alone
    unclipped = build_maple_trainer(
        data,
        model,
        "Pendulum-v1",
        model_env=dataclasses.replace(env_cfg, q_target_clip=False, reward_clip=False),
        loss=loss_cfg,
        trainer=MapleTrainerConfig(**TINY),
        settings=RunSettings(progress=False),
    )
    assert unclipped.loss.q_target_bounds is None and unclipped.model_env.reward_bounds is None


def test_instantiate_builds_the_same_trainer(pendulum):
    from hydra.utils import instantiate

    data, model = pendulum
    env_cfg = ModelEnvConfig(horizon=2, termination="none")
    make = instantiate(MapleTrainerConfig(**TINY), _partial_=True)
    trainer = make(
        data,
        model,
        "Pendulum-v1",
        model_env=env_cfg,
        loss=SequenceSACLossConfig(**TINY_LOSS),
        settings=RunSettings(progress=False),
    )
    assert trainer.config.horizon == 2 and trainer.config.batch_size == 8
    assert trainer.train()["epochs"] == 1
    loss = instantiate(SequenceSACLossConfig(**TINY_LOSS, context=False), obs_dim=3, act_dim=1)
    assert not loss.recurrent


def test_the_readme_example_runs_at_a_tiny_size(tmp_path):
    """The README's training example, as written but smaller (fewer transitions, epochs and
    steps): it builds and trains through ``build_maple_trainer``."""
    code = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)[0]
    assert "build_maple_trainer(" in code and code.count("penalty_coef") == 1
    smaller = {
        '"HalfCheetah-v5", 2000': '"HalfCheetah-v5", 300',
        "max_epochs=3": "max_epochs=1",
        "rollout_batch_size=200": "rollout_batch_size=20",
        "steps_per_epoch=20": "steps_per_epoch=2",
        "epochs=2,": "epochs=1,",
        "eval_every=2": "eval_every=1",
        "eval_max_steps=100": "eval_max_steps=5",
        "checkpoint_every=2": "checkpoint_every=1",
    }
    for old, new in smaller.items():
        assert old in code, old
        code = code.replace(old, new)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "outputs/quickstart/summary.json").is_file()
    assert (tmp_path / "outputs/quickstart/checkpoints/checkpoint.pt").is_file()


def test_the_task_is_resolved_into_a_copy_and_h_is_read_once_from_it():
    """``with_task`` never changes the recipe's config: the run's config (a copy) has the task's
    H and lambda, and the model env config built from it is where the trainer reads them."""
    from types import SimpleNamespace as Dataset

    from hydra import compose, initialize_config_dir

    from torchrl_maple.cli import with_task

    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
        cfg = compose("maple", overrides=["algo=mopo"])
        data = Dataset(metadata={}, path="walker2d-medium-expert-v2.hdf5")
        name, run = with_task(cfg, data, "Walker2d-v5")
    assert name == "walker2d-medium-expert" and cfg.get("task") is None
    assert (cfg.algo.horizon, cfg.algo.penalty_coef) == (5, 1.0)  # the recipe's, unchanged
    env_cfg = ModelEnvConfig.from_config(cfg_plain(run))
    assert (env_cfg.horizon, env_cfg.penalty_coef) == (1, 2.0)  # MOPO's per-task values
    explicit = compose_with_task("hopper-medium")
    assert with_task(explicit, data, "Hopper-v5") == ("hopper-medium", explicit)


def compose_with_task(task: str):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
        return compose("maple", overrides=[f"task={task}"])
