"""Typed configs of a MAPLE/MOPO run, in TorchRL's style (``torchrl.trainers.algorithms.configs``).

Each part of a run is a dataclass subclassing TorchRL's ``ConfigBase`` with a ``_target_``
factory, registered in hydra's ``ConfigStore`` (:func:`register_configs`), whose
``__post_init__`` checks its own values once (a :class:`~torchrl_maple.errors.ConfigError`
naming the recipes' key, e.g. ``trainer.batch_size=0``):

* :class:`ModelEnvConfig` -- H, lambda, the clip of U, member choice, termination, the clips;
* :class:`SequenceSACLossConfig` -- the networks, gamma, alpha and the target entropy;
* :class:`MapleTrainerConfig` -- batches, schedule, evaluation, checkpoints;
* :class:`WorldModelTrainingConfig` -- the ensemble and its training (or a file, or the oracle);
* :class:`RunSettings` -- seed, threads, device, precision, progress, resume;
* the recipes' own settings (:mod:`torchrl_maple.configs.recipes`): :class:`EvaluateConfig`,
  :class:`CollectConfig`, :class:`BehaviorRunConfig`, :class:`TreasureConfig`,
  :class:`HiddenStatesConfig`, :class:`OfflineRunConfig`, :class:`WorldModelRunConfig` and the
  ``dataset`` group's :class:`DatasetConfig`, each built with ``from_config(cfg)``.

:func:`build_maple_trainer` builds a trainer from them in plain Python (the recipes use it
too); ``hydra.utils.instantiate(MapleTrainerConfig(...), _partial_=True)(dataset,
world_model, env_id, model_env=..., loss=...)`` does the same through hydra.
:func:`maple_configs` reads all five from a run's plain config (the recipes' YAML).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

from torchrl_maple.configs.base import SectionConfig
from torchrl_maple.configs.builders import build_loss, build_maple_trainer, build_model_env
from torchrl_maple.configs.loss import SequenceSACLossConfig
from torchrl_maple.configs.model_env import ModelEnvConfig
from torchrl_maple.configs.recipes import (
    RECIPE_CONFIGS,
    BehaviorRunConfig,
    CollectConfig,
    DatasetConfig,
    EvaluateConfig,
    HiddenStatesConfig,
    OfflineRunConfig,
    TreasureConfig,
    WorldModelRunConfig,
)
from torchrl_maple.configs.run import RunSettings
from torchrl_maple.configs.trainer import MapleTrainerConfig
from torchrl_maple.configs.world_model import WorldModelTrainingConfig
from torchrl_maple.errors import ConfigError

__all__ = [
    "BehaviorRunConfig",
    "CollectConfig",
    "ConfigError",
    "DatasetConfig",
    "EvaluateConfig",
    "HiddenStatesConfig",
    "MapleConfigs",
    "MapleTrainerConfig",
    "ModelEnvConfig",
    "OfflineRunConfig",
    "RunSettings",
    "SectionConfig",
    "SequenceSACLossConfig",
    "TreasureConfig",
    "WorldModelRunConfig",
    "WorldModelTrainingConfig",
    "build_loss",
    "build_maple_trainer",
    "build_model_env",
    "maple_configs",
    "register_configs",
]

CONFIG_GROUP = "maple_schema"
"""The ConfigStore group of these configs: apart from the recipes' YAML groups."""

CONFIGS = {
    "model_env": ModelEnvConfig,
    "loss": SequenceSACLossConfig,
    "trainer": MapleTrainerConfig,
    "world_model": WorldModelTrainingConfig,
    "run": RunSettings,
    **RECIPE_CONFIGS,  # the recipes' own settings (configs/recipes.py)
}


def register_configs() -> None:
    """Store the configs in hydra's ``ConfigStore`` as ``maple_schema/<part>`` (e.g.
    ``maple_schema/trainer``), next to TorchRL's own (``torchrl.trainers.algorithms.configs``);
    no name clashes with the recipes' groups (``trainer``, ``algo``, ``world_model``)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    for name, node in CONFIGS.items():
        cs.store(group=CONFIG_GROUP, name=name, node=node)


class MapleConfigs(NamedTuple):
    """The five parts of a MAPLE/MOPO run's config."""

    settings: RunSettings
    trainer: MapleTrainerConfig
    loss: SequenceSACLossConfig
    model_env: ModelEnvConfig
    world_model: WorldModelTrainingConfig


def maple_configs(cfg: Mapping, prefixes: Mapping[str, str] | None = None) -> MapleConfigs:
    """All parts of a run from its plain config (``{"seed": 0, "trainer": {...}, "algo":
    {...}, "world_model": {...}}``), each checked (the first bad value raises
    :class:`ConfigError`)."""
    return MapleConfigs(
        settings=RunSettings.from_config(cfg, prefixes),
        trainer=MapleTrainerConfig.from_config(cfg, prefixes),
        loss=SequenceSACLossConfig.from_config(cfg, prefixes),
        model_env=ModelEnvConfig.from_config(cfg, prefixes),
        world_model=WorldModelTrainingConfig.from_config(cfg, prefixes),
    )
