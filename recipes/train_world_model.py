"""Train MAPLE's dynamics ensemble on an offline dataset (paper App. B.2.1).

Writes ``world_model.pt`` (weights, normaliser, elites, config, dataset fingerprint),
``summary.json`` (holdout MSE per member, elites, epochs, seconds) and CSV logs into hydra's
run directory.

    python recipes/train_world_model.py dataset.path=data/halfcheetah.hdf5
    python recipes/train_world_model.py dataset.path=hc.hdf5 dataset.generate=true \
        dataset.generate_env=HalfCheetah-v5 world_model=mopo
    python recipes/train_world_model.py dataset=smoke world_model=smoke   # < 1 min
    python recipes/train_world_model.py dataset.path=FILE resume=true hydra.run.dir=<killed run>

A run writes its training state to ``checkpoints/world_model_training.pt`` every
``world_model.checkpoint_seconds`` (300); ``resume=true`` in the same run directory continues
from it (same settings and dataset, else one error naming what differs).

The factories (``make_dataset``, ``make_world_model``) are ``torchrl_maple.cli``'s, shared with
``recipes/maple.py`` (same config groups). Run directory: ``outputs/train_world_model/<time>/``.
"""

from __future__ import annotations

from pathlib import Path

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.cli import (
    make_dataset,
    make_logger,
    make_world_model,
    recipe,
)
from torchrl_maple.configs import RunSettings, WorldModelTrainingConfig
from torchrl_maple.configs.recipes import WorldModelRunConfig
from torchrl_maple.errors import ConfigError
from torchrl_maple.io import atomic_write_json
from torchrl_maple.world_model.file_format import check_world_model_file
from torchrl_maple.world_model.resume import training_checkpoint_path


def check_nothing_finished(out: Path) -> None:
    """``resume=true`` in a directory whose model is saved and whose training state is gone
    (deleted on success) would train it again from the start: refuse, before any work."""
    if (out / "world_model.pt").is_file() and not training_checkpoint_path(out).is_file():
        raise ConfigError(
            "resume",
            True,
            f"{out} holds a finished world model (world_model.pt) and no training checkpoint "
            "to resume",
            f"load it with world_model.path={out / 'world_model.pt'}, or train a new one in "
            "another hydra.run.dir",
        )


@recipe("train_world_model")
def main(cfg: DictConfig) -> dict:
    WorldModelRunConfig.from_config(cfg)  # seed, threads, device, precision, the dataset group
    torch.set_num_threads(int(cfg.threads))
    out = Path(HydraConfig.get().runtime.output_dir)
    plain = OmegaConf.to_container(cfg, resolve=True)
    settings = RunSettings.from_config(plain)
    # everything is checked before any collection or training
    wm_cfg = WorldModelTrainingConfig.from_config(plain)
    if wm_cfg.oracle:
        raise ConfigError(
            "world_model",
            "oracle",
            "the oracle is the MuJoCo simulator itself: there is nothing to train",
            "use it directly: recipes/maple.py world_model=oracle",
        )
    if wm_cfg.path:
        check_world_model_file(wm_cfg.path)
    elif settings.resume:
        check_nothing_finished(out)
    dataset = make_dataset(cfg.dataset, out)
    wm_cfg.check_dataset(len(dataset), path=dataset.path)
    logger = make_logger(cfg.logger, str(out), "world_model")
    model, report = make_world_model(
        wm_cfg,
        dataset,
        out,
        seed=settings.seed,
        logger=logger,
        device=settings.device,
        progress=settings.progress,
        resume=settings.resume,
    )
    summary = {
        "dataset": str(dataset.path),
        "env_id": dataset.env_id,
        "n_transitions": len(dataset),
        **model.config(),
        **report,
    }
    summary.pop("history", None)
    atomic_write_json(summary, out / "summary.json")
    return summary


if __name__ == "__main__":
    main()
