"""MAPLE (and MOPO on the same trainer) on an offline dataset: paper Algorithm 1, App. B.

    python recipes/maple.py dataset.path=data/halfcheetah-random-v5.hdf5
    python recipes/maple.py dataset.path=FILE algo=mopo            # or algo=mopo_loose
    python recipes/maple.py dataset.path=FILE world_model.path=outputs/.../world_model.pt
    python recipes/maple.py preset=smoke                           # < 2 min on 2 cores
    python recipes/maple.py dataset.path=FILE resume=true hydra.run.dir=<the killed run's dir>

Without ``world_model.path`` the ensemble is trained first (``recipes/train_world_model.py``'s
factories). Writes into hydra's output directory: ``world_model.pt``, ``checkpoints/``,
``logs/`` (TorchRL logger, CSV by default) and ``summary.json`` (last and best return and
normalized score, epochs, seconds per phase, the learning curve).
"""

from __future__ import annotations

import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from utils import (
    apply_preset,
    make_dataset,
    make_logger,
    make_trainer,
    make_world_model,
    resolve_env_id,
)

from torchrl_maple.io import atomic_write_json


@hydra.main(version_base=None, config_path="config", config_name="maple")
def main(cfg: DictConfig) -> dict:
    cfg = apply_preset(cfg, list(HydraConfig.get().overrides.task))
    torch.set_num_threads(int(cfg.threads))
    out = Path(HydraConfig.get().runtime.output_dir)
    t0 = time.perf_counter()
    dataset = make_dataset(cfg.dataset, out)
    env_id = resolve_env_id(cfg, dataset)
    logger = make_logger(cfg.logger, str(out), cfg.algo.name)
    world_model_file = out / "world_model.pt"
    if not cfg.world_model.get("path") and cfg.get("resume") and world_model_file.exists():
        cfg.world_model.path = str(world_model_file)  # a resumed run reuses its own model
    model, report = make_world_model(
        cfg.world_model,
        dataset,
        out,
        seed=int(cfg.seed),
        logger=logger,
        device=cfg.device,
        progress=bool(cfg.progress),
    )
    world_model_seconds = time.perf_counter() - t0
    trainer = make_trainer(cfg, dataset, model, env_id, str(out), logger=logger)
    summary = trainer.train()
    summary.update(
        algo=cfg.algo.name,
        env_id=env_id,
        dataset=str(dataset.path),
        behavior_return=dataset.stats.return_mean,
        world_model={
            k: report[k] for k in ("holdout_mse_elites", "epochs", "seconds", "path") if k in report
        }
        or {"path": cfg.world_model.path},
    )
    summary["seconds"]["world_model"] = world_model_seconds
    summary["seconds"]["total"] = time.perf_counter() - t0
    atomic_write_json(summary, out / "summary.json")
    return summary


if __name__ == "__main__":
    main()
