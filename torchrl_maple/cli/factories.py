"""``make_*`` factories of the recipes: hydra config sections in, library objects out.

The recipe layer: ``recipes/*.py`` (thin ``main`` functions) and ``recipes/demo.py`` import these
instead of importing each other; the library below ``torchrl_maple.cli`` never sees hydra.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.cli.tasks import task_env_id
from torchrl_maple.data import (
    OfflineDataset,
    collect_dataset,
    dataset_reference,
    read_d4rl,
    resolve_gym_id,
)
from torchrl_maple.data.checks import dataset_plan
from torchrl_maple.data.minari_io import MINARI_PREFIX, read_minari
from torchrl_maple.envs import env_action_bounds, make_model_env
from torchrl_maple.envs.oracle_env import MujocoOracle, make_oracle_env
from torchrl_maple.envs.penalty_check import data_penalty_check
from torchrl_maple.envs.penalty_check import describe as describe_penalty_check
from torchrl_maple.errors import ConfigError
from torchrl_maple.evaluation import gym_env_factory
from torchrl_maple.objectives import (
    SequenceSACLoss,
    make_maple_loss,
    penalized_reward_bounds,
    q_target_bounds,
)
from torchrl_maple.precision import DEFAULT_PRECISION, resolve_precision
from torchrl_maple.trainers import (
    Checkpointing,
    Evaluation,
    HiddenStateRefresh,
    LogMetrics,
    MapleConfig,
    MapleTrainer,
)
from torchrl_maple.world_model.resume import training_checkpoint_path
from torchrl_maple.world_model.training import load_world_model, save_world_model, train_world_model

__all__ = [
    "make_dataset",
    "make_world_model",
    "make_loss",
    "make_env",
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
    cfg: DictConfig,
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
    if cfg.get("oracle"):
        return make_oracle(cfg, dataset)
    if cfg.get("path"):
        model = load_world_model(cfg.path, dataset, device=device)
        return model, {**getattr(model, "report_saved", {}), "path": str(cfg.path)}
    kwargs = OmegaConf.to_container(cfg, resolve=True)
    kwargs.pop("path", None)
    max_seconds = kwargs.pop("max_seconds", None)
    every = kwargs.pop("checkpoint_seconds", None)
    checkpoint = training_checkpoint_path(out_dir)
    log_precision(kwargs.get("precision", DEFAULT_PRECISION), device, "world model")
    model, report = train_world_model(
        dataset,
        **kwargs,
        seed=seed,
        logger=logger,
        progress=progress,
        device=device,
        max_seconds=max_seconds,
        checkpoint=checkpoint if every is not None else None,
        checkpoint_seconds=every,
        resume=resume,
    )
    report["path"] = save_world_model(
        Path(out_dir) / "world_model.pt", model, dataset, config=kwargs, report=report
    )
    checkpoint.unlink(missing_ok=True)  # the model is saved: its training state is not needed
    return model, report


def make_oracle(cfg: DictConfig, dataset: OfflineDataset):
    """``world_model=oracle``: ``(MujocoOracle, report)``; the report says it is the oracle."""
    env_id = cfg.get("env_id") or dataset.env_id
    if not env_id:
        raise ConfigError(
            "world_model.env_id",
            None,
            f"the oracle needs the env it simulates and the dataset {dataset.path} names none",
            "pass env_id=HalfCheetah-v5 (or Hopper-v5, Walker2d-v5)",
        )
    oracle = MujocoOracle(resolve_gym_id(str(env_id)), threads=int(cfg.get("threads") or 1))
    log.info("world model: the %s simulator (oracle dynamics, nothing trained)", oracle.env_id)
    return oracle, {"oracle": True, "env_id": oracle.env_id, "epochs": 0, "path": None}


def log_precision(precision: str, device, what: str) -> str:
    """Log the precision ``precision`` resolves to on ``device`` (``auto``: bf16 only where the
    hardware multiplies bfloat16 natively); returns it."""
    resolved = resolve_precision(precision, device)
    why = (
        " (auto: no native bf16 products here)"
        if precision == "auto" and resolved == "fp32"
        else ""
    )
    log.info("%s: precision %s -> %s on %s%s", what, precision, resolved, device, why)
    return resolved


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


def make_loss(
    algo: DictConfig,
    trainer: DictConfig,
    obs_dim: int,
    act_dim: int,
    bounds: tuple[float, float],
    precision: str = DEFAULT_PRECISION,
) -> SequenceSACLoss:
    return make_maple_loss(
        obs_dim,
        act_dim,
        context=bool(algo.context),
        hidden_size=algo.hidden_size,
        context_dim=algo.context_dim,
        actor_hidden=list(algo.actor_hidden),
        critic_hidden=list(algo.critic_hidden),
        action_low=bounds[0],
        action_high=bounds[1],
        gamma=trainer.gamma,
        alpha_init=trainer.alpha_init,
        target_entropy=trainer.target_entropy,
        precision=precision,
        log_std_head=algo.get("log_std_head"),
    )


def make_env(
    algo: DictConfig,
    model,
    dataset,
    loss,
    env_id: str,
    batch_size: int,
    device="cpu",
    precision: str = DEFAULT_PRECISION,
):
    """The model env owns lambda, the clip of U, the termination rule and the state bounds (and
    with ``algo.reward_clip`` the clip of the penalized reward to the data's range)."""
    reward_bounds = None
    if algo.get("reward_clip", False):
        reward_bounds = penalized_reward_bounds(
            dataset.data["next", "reward"], algo.penalty_coef, algo.penalty_clip
        )
        log.info("%s: imagined rewards clipped to [%.2f, %.2f]", algo.name, *reward_bounds)
    if isinstance(model, MujocoOracle):  # world_model=oracle: the simulator, no penalty
        log.info("%s: oracle dynamics, penalty 0 (penalty_coef unused)", algo.name)
        return make_oracle_env(
            dataset,
            batch_size=batch_size,
            oracle=model,
            recurrent_states=loss.recurrent_states,
            reward_bounds=reward_bounds,
            action_bounds=env_action_bounds(env_id),
            device=device,
        )
    return make_model_env(
        model,
        dataset,
        batch_size=batch_size,
        recurrent_states=loss.recurrent_states,
        termination=algo.termination or env_id,
        penalty_coef=algo.penalty_coef,
        penalty_clip=algo.penalty_clip,
        reward_bounds=reward_bounds,
        penalty_over=algo.penalty_over,
        member_choice=algo.member_choice,
        action_bounds=env_action_bounds(env_id),
        device=device,
        precision=precision,
    )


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
) -> MapleTrainer:
    """The trainer of ``cfg.algo`` with the standard hooks, wired from the config groups
    (``world_model_path``: the file of ``model``, kept in the checkpoint's run config)."""
    algo, tcfg = OmegaConf.create(OmegaConf.to_container(cfg.algo, resolve=True)), cfg.trainer
    log.info("%s: H = %s, lambda = %s", algo.name, algo.horizon, algo.penalty_coef)
    bounds = env_action_bounds(env_id)
    torch.manual_seed(int(cfg.seed))
    precision = cfg.get("precision", DEFAULT_PRECISION)
    log_precision(precision, cfg.get("device", "cpu"), algo.name)
    loss = make_loss(algo, tcfg, dataset.observation_dim, dataset.action_dim, bounds, precision)
    if algo.get("q_target_clip", False):
        low, high = q_target_bounds(
            dataset.data["next", "reward"], tcfg.gamma, algo.penalty_coef, algo.penalty_clip
        )
        loss.set_q_target_bounds((low, high))
        log.info("%s: TD targets clamped to [%.1f, %.1f]", algo.name, low, high)
    config = MapleConfig(
        horizon=int(algo.horizon),
        rollout_batch_size=tcfg.rollout_batch_size,
        model_pool_size=tcfg.model_pool_size,
        batch_size=tcfg.batch_size,
        real_ratio=tcfg.real_ratio,
        lr=tcfg.lr,
        gamma=tcfg.gamma,
        tau=tcfg.tau,
        alpha_init=tcfg.alpha_init,
        target_entropy=tcfg.target_entropy,
        steps_per_epoch=tcfg.steps_per_epoch,
        epochs=tcfg.epochs,
        seed=int(cfg.seed),
    )
    env = make_env(
        algo,
        model,
        dataset,
        loss,
        env_id,
        tcfg.rollout_batch_size,
        cfg.get("device", "cpu"),
        precision,
    )
    info, warning = describe_penalty_check(data_penalty_check(env, dataset), algo.name, env_id)
    log.info(info)
    if warning:
        log.warning(warning)
    hooks = [
        HiddenStateRefresh(tcfg.refresh_every),
        Evaluation(
            gym_env_factory(env_id, num_envs=tcfg.eval_episodes),
            episodes=tcfg.eval_episodes,
            every=tcfg.eval_every,
            max_steps=tcfg.eval_max_steps,
            score_reference=dataset_reference(dataset.metadata),
        ),
        Checkpointing(
            cfg.get("checkpoint_dir") or os.path.join(out_dir, "checkpoints"),
            every=tcfg.checkpoint_every,
            resume=bool(cfg.get("resume", False)),
            config=run_config(cfg, env_id, dataset, world_model_path),
        ),
    ]
    if logger is not None:
        hooks.append(LogMetrics(logger))
    return MapleTrainer(
        dataset,
        env,
        loss,
        config,
        hooks=hooks,
        output_dir=out_dir,
        progress=bool(cfg.get("progress", True)),
    )
