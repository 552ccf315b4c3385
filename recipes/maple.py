"""MAPLE (and MOPO on the same trainer) on an offline dataset: paper Algorithm 1, App. B.

    python recipes/maple.py dataset.path=data/halfcheetah-random-v5.hdf5
    python recipes/maple.py dataset.path=FILE algo=mopo            # or algo=mopo_loose
    python recipes/maple.py dataset.path=FILE world_model.path=outputs/.../world_model.pt
    python recipes/maple.py dataset.path=FILE task=hopper-medium-replay  # per-task H, lambda
    python recipes/maple.py +experiment=smoke                      # < 1 min on 2 cores
    python recipes/maple.py dataset.path=FILE budget=cpu           # smoke, paper
    python recipes/maple.py dataset.path=FILE budget.updates=N      # N updates as trainer.epochs
    python recipes/maple.py dataset.path=FILE resume=true hydra.run.dir=<the killed run's dir>

Without ``world_model.path`` the ensemble is trained first (``recipes/train_world_model.py``'s
factories). Without ``task=``, the task (per-task H and lambda) comes from the dataset's
metadata (env id + quality); an unknown one runs with the algo's defaults after one warning.
Writes into the run directory (``outputs/maple/<time>/``, see ``torchrl_maple.cli.app``):
``world_model.pt``, ``checkpoints/``, ``logs/`` (TorchRL logger, CSV by default) and
``summary.json`` (last and best return and normalized score, epochs, seconds per phase, the
learning curve, the task, H and lambda used, the resolved config, ``status`` and the evaluation
``protocol``). A run that stops on NaN or an error writes a ``summary.json`` marked
``status: stopped`` with the ``reason``; ``resume=true`` on a directory with nothing to resume
(no checkpoint, world-model training state or world model) is refused.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.baselines import benchmark_summary
from torchrl_maple.baselines.summary import eval_protocol, write_stopped_summary
from torchrl_maple.checkpoint import check_resume_dir, check_run_folder
from torchrl_maple.cli import (
    check_budget_run,
    make_dataset,
    make_logger,
    make_trainer,
    make_world_model,
    recipe,
    resolve_env_id,
    with_task,
)
from torchrl_maple.cli.factories import run_config as checkpoint_config
from torchrl_maple.configs import MapleConfigs, ModelEnvConfig, maple_configs
from torchrl_maple.configs.recipes import WorldModelRunConfig
from torchrl_maple.data.checks import check_dataset_env
from torchrl_maple.io import atomic_write_json
from torchrl_maple.precision import resolve_precision
from torchrl_maple.world_model.file_format import check_world_model_file
from torchrl_maple.world_model.resume import training_checkpoint_path


def validate_run(cfg: DictConfig) -> MapleConfigs:
    """Everything that needs no dataset, before any collection or training: the typed configs
    of the whole config (each checks its values) and a world model to load (readable,
    checksum). Returns the configs."""
    parts = maple_configs(OmegaConf.to_container(cfg, resolve=True))
    if parts.world_model.path:
        check_world_model_file(parts.world_model.path)
    return parts


def validate_data(
    cfg: DictConfig, parts: MapleConfigs, dataset, env_id: str, out: Path
) -> MapleConfigs:
    """Once the dataset is read and the task resolved, before any training: the dataset against
    the env and the config (termination rule, size, world model dims) and, on resume, the
    checkpoint (checksum) and its config against this one. Returns the configs with the model
    env's H and lambda of the task (read here, once)."""
    check_dataset_env(dataset, env_id, allow_env_mismatch=bool(cfg.get("allow_env_mismatch")))
    run_config = checkpoint_config(cfg, env_id, dataset)  # as make_trainer's checkpoints keep it
    parts = parts._replace(model_env=ModelEnvConfig.from_config(run_config))
    parts.model_env.check_termination(env_id)
    parts.world_model.check_dataset(len(dataset))
    if parts.world_model.path:
        check_world_model_file(parts.world_model.path, dataset)
    if parts.settings.resume:
        check_resume_dir(cfg.get("checkpoint_dir") or out / "checkpoints", run_config, "maple")
    return parts


@recipe("maple", extra_groups=("experiment",))
def main(cfg: DictConfig) -> dict:
    check_budget_run(cfg, HydraConfig.get().overrides.task)  # algo, budget, no conflict
    WorldModelRunConfig.from_config(cfg)  # run settings and dataset group
    torch.set_num_threads(int(cfg.threads))
    out = Path(HydraConfig.get().runtime.output_dir)
    t0 = time.perf_counter()
    configs = validate_run(cfg)
    checkpoints = Path(cfg.get("checkpoint_dir") or out / "checkpoints")
    resumable = [
        checkpoints / "checkpoint.pt",
        training_checkpoint_path(out),
        out / "world_model.pt",
    ]
    # before the dataset is read
    check_run_folder(configs.settings.resume, out, resumable)
    dataset = make_dataset(cfg.dataset, out)
    env_id = resolve_env_id(cfg, dataset)
    task, cfg = with_task(cfg, dataset, env_id)  # the run's config, H and lambda resolved once
    configs = validate_data(cfg, configs, dataset, env_id, out)
    fields = dict(
        algo=cfg.algo.name,
        seed=configs.settings.seed,
        budget=cfg.budget.name if cfg.get("budget") is not None else None,
        env_id=env_id,
        dataset=dataset,
        task=task,
        steps_per_epoch=configs.trainer.steps_per_epoch,
        protocol=eval_protocol(
            episodes=configs.trainer.eval_episodes, max_steps=configs.trainer.eval_max_steps
        ),
    )
    parts: dict = {}
    try:
        summary = train_run(cfg, configs, dataset, env_id, out, t0, parts)
    except Exception as err:  # NaN or any error: a summary marked stopped, never finished
        partial = parts["trainer"].summary() if "trainer" in parts else None
        write_stopped_summary(out, err, partial, **fields)
        raise
    summary.update(task=task, behavior_return=dataset.stats.return_mean)
    summary = benchmark_summary(summary, **fields)
    atomic_write_json(summary, out / "summary.json")
    return summary


def train_run(
    cfg: DictConfig,
    configs: MapleConfigs,
    dataset,
    env_id: str,
    out: Path,
    t0: float,
    parts: dict,
) -> dict:
    """The world model (loaded, resumed or trained), then MAPLE/MOPO; the summary with the
    run's settings, precision, world-model report and seconds (``parts["trainer"]``: the
    trainer, once built, for a stopped summary)."""
    settings = configs.settings
    logger = make_logger(cfg.logger, str(out), cfg.algo.name)
    wm_cfg = configs.world_model
    own_model = out / "world_model.pt"
    if not wm_cfg.path and settings.resume and own_model.exists():
        # a resumed run reuses its own model (checksum checked)
        wm_cfg = dataclasses.replace(wm_cfg, path=str(own_model))
    model, report = make_world_model(
        wm_cfg,
        dataset,
        out,
        seed=settings.seed,
        logger=logger,
        device=settings.device,
        progress=settings.progress,
        resume=settings.resume,  # a run killed while its world model trained
    )
    world_model_seconds = time.perf_counter() - t0
    trainer = parts["trainer"] = make_trainer(
        cfg, dataset, model, env_id, str(out), logger=logger, parts=configs
    )
    summary = trainer.train()
    report_keys = ("holdout_mse_elites", "normalized_mse", "epochs", "seconds", "path", "oracle")
    summary.update(
        algo=cfg.algo.name,
        env_id=env_id,
        horizon=configs.model_env.horizon,
        penalty_coef=float(configs.model_env.penalty_coef),
        dataset=str(dataset.path),
        # what `precision` (auto: bf16 only on hardware with native bf16 products) became on
        # this machine, so runs from different CPUs can be told apart
        precision=resolve_precision(settings.precision, settings.device),
        world_model={k: report[k] for k in report_keys if k in report},
    )
    summary["seconds"]["world_model"] = world_model_seconds
    # the run's wall-clock: this process, and the training loops of the ones it resumed
    summary["seconds"]["total"] = time.perf_counter() - t0 + trainer.resumed_seconds
    summary["resolved_config"] = OmegaConf.to_container(cfg, resolve=True)
    return summary


if __name__ == "__main__":
    main()
