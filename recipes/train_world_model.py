"""Train MAPLE's dynamics ensemble on an offline dataset (paper App. B.2.1).

Writes ``world_model.pt`` (weights, normaliser, elites, config, dataset fingerprint),
``summary.json`` (holdout MSE per member, elites, epochs, seconds) and CSV logs into hydra's
output directory.

    python recipes/train_world_model.py dataset.path=data/halfcheetah.hdf5
    python recipes/train_world_model.py dataset.path=/tmp/hc.hdf5 \
        dataset.generate_env=HalfCheetah-v5 world_model=mopo
    python recipes/train_world_model.py preset=smoke

Other recipes reuse :func:`make_dataset` and :func:`make_world_model` (same config groups).
"""

from __future__ import annotations

import os
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import get_logger

from torchrl_maple.data import OfflineDataset, collect_dataset, read_d4rl
from torchrl_maple.io import atomic_write_json
from torchrl_maple.trainers.world_model import load_world_model, save_world_model, train_world_model


def apply_preset(cfg: DictConfig, overrides: list[str] = ()) -> DictConfig:
    """Merge ``cfg.presets[cfg.preset]`` over ``cfg``, then the command line's ``a.b=v``
    ``overrides`` again, so that they beat the preset (a clear error for an unknown preset)."""
    if cfg.get("preset") is None:
        return cfg
    presets = cfg.get("presets") or {}
    if cfg.preset not in presets:
        raise ValueError(f"unknown preset={cfg.preset!r}; known: {sorted(presets)}")
    dotted = [o.lstrip("+~") for o in overrides if "." in o.split("=", 1)[0]]
    dotted = [o for o in dotted if not o.startswith("hydra.")]
    return OmegaConf.merge(cfg, presets[cfg.preset], OmegaConf.from_dotlist(dotted))


def make_dataset(cfg: DictConfig, out_dir: Path) -> OfflineDataset:
    """Read ``cfg.path``; collect it first when missing and ``cfg.generate_env`` is set."""
    path = cfg.path
    if path is None and cfg.generate_env is None:
        raise ValueError(
            "set dataset.path=FILE (a D4RL-format HDF5), or dataset.generate_env=ENV "
            "to collect random data"
        )
    if path is None:
        path = out_dir / f"{cfg.generate_env}_random_{cfg.generate_size}.hdf5"
    if not os.path.exists(path) and cfg.generate_env is not None:
        collect_dataset(
            cfg.generate_env, int(cfg.generate_size), seed=int(cfg.generate_seed), path=path
        )
    return read_d4rl(path, env_id=cfg.env_id)


def make_world_model(
    cfg: DictConfig,
    dataset: OfflineDataset,
    out_dir: Path,
    *,
    seed: int = 0,
    logger=None,
    device="cpu",
    progress: bool = True,
):
    """Load ``cfg.path`` when set, else train on ``dataset`` and save into ``out_dir``.

    Returns ``(model, report)``; the report is ``{}`` for a loaded model.
    """
    if cfg.get("path"):
        return load_world_model(cfg.path, dataset, device=device), {}
    kwargs = OmegaConf.to_container(cfg, resolve=True)
    kwargs.pop("path", None)
    max_seconds = kwargs.pop("max_seconds", None)
    model, report = train_world_model(
        dataset,
        **kwargs,
        seed=seed,
        logger=logger,
        progress=progress,
        device=device,
        max_seconds=max_seconds,
    )
    report["path"] = save_world_model(out_dir / "world_model.pt", model, dataset, config=kwargs)
    return model, report


@hydra.main(version_base=None, config_path="config", config_name="train_world_model")
def main(cfg: DictConfig) -> dict:
    cfg = apply_preset(cfg, list(HydraConfig.get().overrides.task))
    torch.set_num_threads(int(cfg.threads))
    out = Path(HydraConfig.get().runtime.output_dir)
    dataset = make_dataset(cfg.dataset, out)
    logger = get_logger(cfg.logger, logger_name=str(out), experiment_name="world_model")
    model, report = make_world_model(
        cfg.world_model,
        dataset,
        out,
        seed=int(cfg.seed),
        logger=logger,
        device=cfg.device,
        progress=bool(cfg.progress),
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
