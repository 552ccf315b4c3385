"""``make_*`` factories of the recipes: hydra config sections in, library objects out.

The recipe layer: ``recipes/*.py`` (thin ``main`` functions) and ``recipes/demo.py`` import these
instead of importing each other; the library below ``torchrl_maple.cli`` never sees hydra
(``torchrl_maple.configs`` builds on TorchRL's config system but reads plain mappings). The
config groups become the typed configs (:func:`~torchrl_maple.configs.maple_configs`) and
:func:`~torchrl_maple.configs.build_maple_trainer` builds the trainer, as it does for users.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_maple.cli.tasks import task_env_id
from torchrl_maple.configs import (
    MapleConfigs,
    WorldModelTrainingConfig,
    build_maple_trainer,
    maple_configs,
)
from torchrl_maple.configs.builders import log_precision
from torchrl_maple.data import (
    OfflineDataset,
    collect_dataset,
    read_d4rl,
    resolve_gym_id,
)
from torchrl_maple.data.checks import dataset_plan
from torchrl_maple.data.minari_io import MINARI_PREFIX, read_minari
from torchrl_maple.envs.oracle_env import MujocoOracle
from torchrl_maple.errors import ConfigError
from torchrl_maple.trainers import MapleTrainer
from torchrl_maple.world_model.resume import training_checkpoint_path
from torchrl_maple.world_model.training import load_world_model, save_world_model, train_world_model

__all__ = [
    "make_dataset",
    "make_world_model",
    "make_trainer",
    "resolve_env_id",
]
log = logging.getLogger(__name__)


def make_dataset(cfg: DictConfig, out_dir: Path) -> OfflineDataset:
    """Read ``cfg.path``; collect uniform-random data first only when asked
    (:func:`~torchrl_maple.data.checks.dataset_plan`: ``cfg.generate=true`` for a path the user
    gave, never over an existing file; ``cfg.generate_env`` without a path: into ``out_dir``).
    A Minari dataset: ``cfg.path=minari:<id or folder>`` or ``cfg.id`` (``dataset=minari``)."""
    source = minari_source(cfg)
    if source is not None:
        return read_minari(source, env_id=cfg.get("env_id"))
    path, generate = dataset_plan(
        cfg.path,
        generate=bool(cfg.get("generate", False)),
        generate_env=cfg.generate_env,
        default_dir=out_dir,
        size=cfg.generate_size,
    )
    if generate:
        log.info("collecting %d %s steps into %s", cfg.generate_size, cfg.generate_env, path)
        collect_dataset(
            cfg.generate_env, int(cfg.generate_size), seed=int(cfg.generate_seed), path=path
        )
    return read_d4rl(path, env_id=cfg.env_id)


def minari_source(cfg: DictConfig) -> str | None:
    """The Minari dataset the ``dataset`` group names (``id``, or a ``minari:`` path), if any."""
    if cfg.get("id"):
        return str(cfg.id)
    path = cfg.get("path")
    if isinstance(path, str) and path.startswith(MINARI_PREFIX):
        return path
    if "id" in cfg and path is None:
        raise ConfigError(
            "dataset.id",
            None,
            "dataset=minari names no Minari dataset",
            "pass dataset.id=mujoco/hopper/medium-v0 (a local id) or dataset.path=minari:FOLDER",
        )
    return None


def make_world_model(
    cfg: DictConfig | WorldModelTrainingConfig,
    dataset: OfflineDataset,
    out_dir: Path,
    *,
    seed: int = 0,
    logger=None,
    device="cpu",
    progress: bool = True,
    resume: bool = False,
):
    """Load ``cfg.path`` when set, else train on ``dataset`` and save into ``out_dir``.

    Training writes its state to ``out_dir/checkpoints/world_model_training.pt`` every
    ``cfg.checkpoint_seconds`` (``null``: never); ``resume`` continues from that file when it
    exists; it is deleted once ``world_model.pt`` is saved. Returns ``(model, report)``; a
    loaded model's report is the one saved with it. ``cfg.oracle``: the MuJoCo simulator of
    ``cfg.env_id`` (default: the dataset's env) instead, nothing trained
    (:class:`~torchrl_maple.envs.MujocoOracle`).
    """
    wm = world_model_config(cfg)
    if wm.oracle:
        return make_oracle(wm, dataset)
    if wm.path:
        model = load_world_model(wm.path, dataset, device=device)
        return model, {**getattr(model, "report_saved", {}), "path": str(wm.path)}
    kwargs = wm.training_kwargs()
    every = wm.checkpoint_seconds
    checkpoint = training_checkpoint_path(out_dir)
    log_precision(wm.precision, device, "world model")
    model, report = train_world_model(
        dataset,
        **kwargs,
        seed=seed,
        logger=logger,
        progress=progress,
        device=device,
        max_seconds=wm.max_seconds,
        checkpoint=checkpoint if every is not None else None,
        checkpoint_seconds=every,
        resume=resume,
    )
    report["path"] = save_world_model(
        Path(out_dir) / "world_model.pt", model, dataset, config=kwargs, report=report
    )
    checkpoint.unlink(missing_ok=True)  # the model is saved: its training state is not needed
    return model, report


def world_model_config(cfg) -> WorldModelTrainingConfig:
    """The ``world_model`` group as its typed config (one given already is returned as is;
    a section without ``checkpoint_seconds`` writes no training state, as it always has)."""
    if isinstance(cfg, WorldModelTrainingConfig):
        return cfg
    plain = OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else cfg
    plain = {"checkpoint_seconds": None, **dict(plain)}
    return WorldModelTrainingConfig.from_config({"world_model": plain})


def make_oracle(cfg, dataset: OfflineDataset):
    """``world_model=oracle``: ``(MujocoOracle, report)``; the report says it is the oracle."""
    cfg = world_model_config(cfg)
    env_id = cfg.env_id or dataset.env_id
    if not env_id:
        raise ConfigError(
            "world_model.env_id",
            None,
            f"the oracle needs the env it simulates and the dataset {dataset.path} names none",
            "pass env_id=HalfCheetah-v5 (or Hopper-v5, Walker2d-v5)",
        )
    oracle = MujocoOracle(resolve_gym_id(str(env_id)), threads=int(cfg.threads or 1))
    log.info("world model: the %s simulator (oracle dynamics, nothing trained)", oracle.env_id)
    return oracle, {"oracle": True, "env_id": oracle.env_id, "epochs": 0, "path": None}


def resolve_env_id(cfg: DictConfig, dataset: OfflineDataset) -> str:
    """The env to deploy in: ``cfg.env_id``, else ``cfg.dataset.env_id`` (both explicit: they win
    over the file, and :func:`~torchrl_maple.data.checks.check_dataset_env` then refuses a file
    whose shapes or metadata do not fit them), else the dataset's metadata, else the task's,
    else a clear error."""
    explicit = cfg.get("env_id") or cfg.dataset.get("env_id")
    env_id = explicit or dataset.env_id or task_env_id(cfg)
    if env_id is None:
        raise ConfigError(
            "env_id",
            None,
            f"the dataset {dataset.path} has no env_id in its metadata",
            "pass env_id=HalfCheetah-v5 (a gymnasium id)",
        )
    return resolve_gym_id(str(env_id))


def run_config(
    cfg: DictConfig, env_id: str, dataset: OfflineDataset, world_model_path=None
) -> dict:
    """The config a checkpoint keeps, with the env, the dataset file and the world model file the
    run actually used (``load_policy``, ``recipes/evaluate.py`` and ``recipes/hidden_states.py``
    read them), also where the config left them to the dataset's metadata or the caller."""
    config = OmegaConf.to_container(cfg, resolve=True)
    config["env_id"] = config.get("env_id") or env_id
    for key, path in (("dataset", dataset.path), ("world_model", world_model_path)):
        section = config.get(key)
        if isinstance(section, dict) and not section.get("path") and path:
            section["path"] = os.path.abspath(path)
    return config


def make_trainer(
    cfg: DictConfig,
    dataset: OfflineDataset,
    model,
    env_id: str,
    out_dir: str,
    *,
    logger=None,
    world_model_path=None,
    parts: MapleConfigs | None = None,
) -> MapleTrainer:
    """The trainer of ``cfg.algo`` with the standard hooks: the typed configs of the config
    groups (:func:`~torchrl_maple.configs.maple_configs`, each checked) built by
    :func:`~torchrl_maple.configs.build_maple_trainer` (``world_model_path``: the file of
    ``model``, kept in the checkpoint's run config; ``parts``: the configs already built from
    ``cfg``)."""
    parts = parts or maple_configs(OmegaConf.to_container(cfg, resolve=True))
    return build_maple_trainer(
        dataset,
        model,
        env_id,
        model_env=parts.model_env,
        loss=parts.loss,
        trainer=parts.trainer,
        settings=parts.settings,
        output_dir=out_dir,
        checkpoint_dir=cfg.get("checkpoint_dir") or os.path.join(out_dir, "checkpoints"),
        run_config=run_config(cfg, env_id, dataset, world_model_path),
        logger=logger,
        name=str(cfg.algo.name),
    )
