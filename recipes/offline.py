"""Model-free offline baselines (IQL, CQL, TD3+BC, BC) on TorchRL's losses, on the same
datasets, evaluation, loggers and budgets as MAPLE (docs/baselines.md).

    python recipes/offline.py algo=iql dataset.path=FILE [seed=S] [budget=cpu|smoke|paper]
    python recipes/offline.py algo=td3bc dataset.path=FILE budget.updates=20000 hydra.run.dir=DIR
    python recipes/offline.py algo=bc dataset.path=FILE budget=none budget.updates=N  # eval at N
    python recipes/offline.py algo=cql dataset.path=FILE resume=true hydra.run.dir=<killed run>

Writes into hydra's output directory: ``logs/`` (TorchRL logger, CSV by default),
``checkpoints/checkpoint.pt`` (every evaluation; ``resume=true`` continues from it) and
``summary.json`` (last/best return and normalized score, curve over gradient updates, seconds,
task, algo, seed, budget, env_id, dataset, updates, ``status`` and the evaluation ``protocol``).
A run that stops on NaN or an error writes a ``summary.json`` marked ``status: stopped`` with
the ``reason`` (the sweep runs it again). A checkpoint keeps the run's config: ``resume=true``
refuses another algo, dataset, env, seed, batch size or budget, naming the keys that differ,
and refuses a directory without a checkpoint.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.algorithms import MODEL_FREE, algorithm_names, get_algorithm
from torchrl_maple.baselines import (
    BaselineTrainer,
    OfflineConfig,
    benchmark_summary,
    make_baseline,
    resolve_budget,
)
from torchrl_maple.baselines.hparams import check_hparams
from torchrl_maple.baselines.summary import eval_protocol, write_stopped_summary
from torchrl_maple.checkpoint import check_resume_dir, check_run_folder
from torchrl_maple.cli import (
    make_dataset,
    make_logger,
    recipe,
    resolve_env_id,
    with_task,
)
from torchrl_maple.configs.recipes import OfflineRunConfig
from torchrl_maple.data.checks import check_dataset_env
from torchrl_maple.envs import env_action_bounds
from torchrl_maple.errors import ConfigError
from torchrl_maple.io import atomic_write_json

log = logging.getLogger(__name__)


def check_algo(cfg: DictConfig) -> str:
    """A model-free algorithm of the registry (``algo.module``, if set, is imported first: an
    algorithm outside the package registers itself there)."""
    name = cfg.algo.name
    module = cfg.algo.get("module")
    if module and name not in algorithm_names(MODEL_FREE):
        get_algorithm(name, module=module)
    names = algorithm_names(MODEL_FREE)
    if name not in names or cfg.algo.get("kind") != "offline":
        raise ConfigError(
            "algo",
            name,
            f"not a model-free baseline (recipes/offline.py runs {'|'.join(names)})",
            f"run recipes/maple.py algo={name}, or pass algo=iql",
        )
    return name


BASELINE_CONFIG_DIR = Path(__file__).parent / "config" / "baseline"


def apply_task_settings(cfg: DictConfig, task: str | None) -> None:
    """The references' per-task values (``config/baseline/<algo>/<task>.yaml``) for a task read
    from the dataset's metadata: with ``task=`` the defaults list composes that file itself.
    A command-line ``algo.hparams.<key>=`` keeps precedence."""
    choices = HydraConfig.get().runtime.choices
    path = BASELINE_CONFIG_DIR / cfg.algo.name / f"{task}.yaml"
    if task is None or choices.get("task") is not None or not path.is_file():
        return
    given = {
        o.lstrip("+~").split("=", 1)[0].removeprefix("algo.hparams.")
        for o in HydraConfig.get().overrides.task
        if o.lstrip("+~").startswith("algo.hparams.")
    }
    values = {k: v for k, v in OmegaConf.load(path).items() if k not in given}
    cfg.algo.hparams = OmegaConf.merge(cfg.algo.hparams, values)
    log.info("%s: the settings of baseline/%s/%s.yaml", cfg.algo.name, cfg.algo.name, task)


def offline_config(cfg: DictConfig, budget: dict) -> OfflineConfig:
    """The schedule of ``budget`` (a budget's batch size and step limit over the config's)."""
    return OfflineConfig(
        updates=budget["updates"],
        batch_size=budget["batch_size"] or int(cfg.batch_size),
        eval_every=budget["eval_every"],
        eval_episodes=budget["eval_episodes"] or 10,
        eval_max_steps=budget["eval_max_steps"] or cfg.get("eval_max_steps"),
        seed=int(cfg.seed),
    )


def run_config(cfg: DictConfig, env_id: str, dataset, budget: dict) -> dict:
    """What a checkpoint of this run keeps and a resume must match: the resolved config with
    the env and dataset actually used, the resolved budget and the effective batch size and
    step limit (:func:`~torchrl_maple.checkpoint.check_resume_config`)."""
    config = OmegaConf.to_container(cfg, resolve=True)
    schedule = offline_config(cfg, budget)
    config.update(
        env_id=env_id,
        budget={k: v for k, v in budget.items() if k != "dataset_size"},
        batch_size=schedule.batch_size,
        eval_max_steps=schedule.eval_max_steps,
    )
    config["dataset"] = {**config.get("dataset", {}), "path": str(dataset.path)}
    return config


def make_offline_trainer(
    cfg: DictConfig, dataset, env_id: str, out: Path, budget: dict, config: dict | None = None
):
    """The baseline of ``cfg.algo`` on ``dataset`` with the schedule of ``budget``; its
    checkpoints keep ``config`` (:func:`run_config`)."""
    name = cfg.algo.name
    stats = dataset.stats
    baseline = make_baseline(
        name,
        dataset.observation_dim,
        dataset.action_dim,
        action_bounds=env_action_bounds(env_id),
        obs_mean=stats.obs_mean,
        obs_std=stats.obs_std,
        hparams=OmegaConf.to_container(cfg.algo.hparams, resolve=True),
        seed=int(cfg.seed),
    )
    return BaselineTrainer(
        dataset,
        baseline,
        offline_config(cfg, budget),
        env_id,
        logger=make_logger(cfg.logger, str(out), name),
        checkpoint_dir=out / "checkpoints",
        resume=bool(cfg.resume),
        progress=bool(cfg.progress),
        run_config=config,
    )


@recipe("offline")
def main(cfg: DictConfig) -> dict:
    name = check_algo(cfg)
    OfflineRunConfig.from_config(cfg)  # every key before the dataset is read
    algo = OmegaConf.to_container(cfg.algo, resolve=True)
    check_hparams(str(algo.get("name")), algo.get("hparams") or {})  # the baseline's own
    budget = resolve_budget(OmegaConf.to_container(cfg.budget, resolve=True), name)
    torch.set_num_threads(int(cfg.threads))
    out = Path(HydraConfig.get().runtime.output_dir)
    checkpoints = out / "checkpoints"
    check_run_folder(cfg.resume, out, [checkpoints / "checkpoint.pt"])
    t0 = time.perf_counter()
    dataset = make_dataset(cfg.dataset, out)
    env_id = resolve_env_id(cfg, dataset)
    check_dataset_env(dataset, env_id, allow_env_mismatch=bool(cfg.allow_env_mismatch))
    task, cfg = with_task(cfg, dataset, env_id)  # the run's config: a copy with the task
    apply_task_settings(cfg, task)  # before run_config: a resume compares the settings used
    config = run_config(cfg, env_id, dataset, budget)
    if cfg.resume:  # the checkpoint (checksum) and its config against this one, before training
        check_resume_dir(checkpoints, config, name)
    schedule = offline_config(cfg, budget)
    fields = dict(
        algo=name,
        seed=int(cfg.seed),
        budget=budget["name"],
        env_id=env_id,
        dataset=dataset,
        task=task,
        protocol=eval_protocol(
            episodes=schedule.eval_episodes,
            max_steps=schedule.eval_max_steps,
            seed=schedule.eval_seed,
        ),
    )
    trainer = make_offline_trainer(cfg, dataset, env_id, out, budget, config)
    try:
        summary = trainer.train()
    except Exception as err:  # NaN or any error: a summary marked stopped, never finished
        write_stopped_summary(out, err, trainer.summary(), **fields)
        raise
    # the run's wall-clock: this process, and the training loops of the ones it resumed
    summary["seconds"]["total"] = time.perf_counter() - t0 + trainer.resumed_seconds
    summary["behavior_return"] = dataset.stats.return_mean
    summary = benchmark_summary(summary, **fields)
    atomic_write_json(summary, out / "summary.json")
    return summary


if __name__ == "__main__":
    main()
