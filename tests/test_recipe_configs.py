"""The recipes' own settings as typed configs (``torchrl_maple.configs.recipes``): each one
builds from its recipe's YAML as composed, checks its values in ``__post_init__`` and is
stored under ``maple_schema`` next to the run's configs."""

from __future__ import annotations

from pathlib import Path

import pytest

from torchrl_maple.configs import (
    BehaviorRunConfig,
    CollectConfig,
    DatasetConfig,
    EvaluateConfig,
    HiddenStatesConfig,
    OfflineRunConfig,
    TreasureConfig,
    WorldModelRunConfig,
    register_configs,
)
from torchrl_maple.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parents[1] / "recipes" / "config"

RECIPES = [
    ("behavior", BehaviorRunConfig, [], ("sac.batch_size=0", "sac.batch_size")),
    ("collect", CollectConfig, [], ("size=0", "size")),
    ("treasure", TreasureConfig, [], ("ppo.minibatches=1024", "ppo.minibatches")),
    ("hidden_states", HiddenStatesConfig, [], ("pca_steps=[11]", "pca_steps")),
    ("evaluate", EvaluateConfig, [], ("perturb=gravity:0", "perturb")),
    ("offline", OfflineRunConfig, [], ("batch_size=0", "batch_size")),
    ("train_world_model", WorldModelRunConfig, [], ("dataset.generate_size=0", "dataset")),
]


def _compose(name: str, overrides: list[str]):
    from hydra import compose, initialize_config_dir

    import torchrl_maple.cli  # noqa: F401  (the recipes' resolvers)

    with initialize_config_dir(str(CONFIG_DIR), version_base=None):
        return compose(name, overrides=overrides)


@pytest.mark.parametrize("name, config, overrides, bad", RECIPES, ids=[r[0] for r in RECIPES])
def test_each_recipe_config_reads_its_yaml_and_names_a_bad_key(name, config, overrides, bad):
    settings = config.from_config(_compose(name, overrides))
    assert isinstance(settings, config)
    override, key = bad
    with pytest.raises(ConfigError, match=key):
        config.from_config(_compose(name, [*overrides, override]))


def test_run_settings_are_checked_before_the_fields():
    with pytest.raises(ConfigError, match="seed"):
        CollectConfig.from_config({"seed": -1, "size": 0})
    with pytest.raises(ConfigError, match="overwrite"):
        CollectConfig.from_config({"overwrite": "maybe", "size": 10})


def test_dataset_config_names_its_keys(tmp_path):
    with pytest.raises(ConfigError, match="dataset.path"):
        DatasetConfig.from_config({"dataset": {"path": str(tmp_path)}})
    with pytest.raises(ConfigError, match="dataset.generate_seed"):
        DatasetConfig.from_config({"dataset": {"generate_seed": -1}})
    assert DatasetConfig.from_config({}).generate is False


def test_recipe_configs_are_stored_under_maple_schema():
    from hydra.core.config_store import ConfigStore

    register_configs()
    stored = set(ConfigStore.instance().repo["maple_schema"])
    assert {"evaluate.yaml", "collect.yaml", "treasure.yaml", "dataset.yaml"} <= stored
