"""``make_*`` factories of the MAPLE recipe: hydra config sections in, library objects out.

Shared with ``recipes/demo.py``; the dataset and world-model factories are
``recipes/train_world_model.py``'s (same config groups).
"""

from __future__ import annotations

import logging
import os
import sys

import torch
from omegaconf import DictConfig, OmegaConf

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from train_world_model import (  # noqa: E402
    apply_preset,  # noqa: E402
    make_dataset,
    make_world_model,
)

from torchrl_maple.data import OfflineDataset, env_family, resolve_gym_id  # noqa: E402
from torchrl_maple.envs import env_action_bounds, make_model_env  # noqa: E402
from torchrl_maple.objectives import SequenceSACLoss, make_maple_loss  # noqa: E402
from torchrl_maple.trainers import (  # noqa: E402
    Checkpointing,
    Evaluation,
    HiddenStateRefresh,
    LogMetrics,
    MapleConfig,
    MapleTrainer,
)

__all__ = [
    "apply_preset",
    "make_dataset",
    "make_world_model",
    "make_trainer",
    "resolve_env_id",
    "resolve_algo",
    "make_logger",
]
log = logging.getLogger(__name__)
QUALITIES = ("medium-expert", "medium-replay", "random", "medium", "expert")


def resolve_env_id(cfg: DictConfig, dataset: OfflineDataset) -> str:
    """``cfg.env_id``, else the dataset's metadata, else a clear error."""
    env_id = cfg.get("env_id") or dataset.env_id or cfg.dataset.get("env_id")
    if env_id is None:
        raise ValueError(
            f"the dataset {dataset.path} has no env_id in its metadata: pass "
            "env_id=HalfCheetah-v5 (a gymnasium id)"
        )
    return resolve_gym_id(str(env_id))


def dataset_quality(dataset: OfflineDataset) -> str | None:
    """``random`` / ``medium`` / ... from the metadata or the file name, if it says."""
    meta = dataset.metadata
    for text in (
        meta.get("quality"),
        meta.get("behavior_policy"),
        meta.get("name"),
        os.path.basename(str(dataset.path or "")),
    ):
        for quality in QUALITIES:
            if text and quality in str(text).lower().replace("_", "-"):
                return quality
    return None


def resolve_algo(algo: DictConfig, env_id: str, dataset: OfflineDataset) -> DictConfig:
    """Fill MOPO's per-task ``horizon`` and ``penalty_coef`` when they are ``null``."""
    algo = OmegaConf.create(OmegaConf.to_container(algo, resolve=True))
    if algo.horizon is not None and algo.penalty_coef is not None:
        return algo
    family, quality = env_family(env_id), dataset_quality(dataset)
    table = algo.get("per_task") or {}
    horizon, coef = table.get(family, {}).get(quality, algo.get("default_task", [5, 1.0]))
    if family not in table or quality not in table[family]:
        log.warning(
            "no MOPO setting for %s/%s: using H=%s, lambda=%s", family, quality, horizon, coef
        )
    algo.horizon = algo.horizon if algo.horizon is not None else int(horizon)
    algo.penalty_coef = algo.penalty_coef if algo.penalty_coef is not None else float(coef)
    return algo


def make_loss(
    algo: DictConfig, trainer: DictConfig, obs_dim: int, act_dim: int, bounds: tuple[float, float]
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
    )


def make_env(algo: DictConfig, model, dataset, loss, env_id: str, batch_size: int, device="cpu"):
    """The model env owns lambda, the clip of U, the termination rule and the state bounds."""
    return make_model_env(
        model,
        dataset,
        batch_size=batch_size,
        recurrent_states=loss.recurrent_states,
        termination=algo.termination or env_id,
        penalty_coef=algo.penalty_coef,
        penalty_clip=algo.penalty_clip,
        penalty_over=algo.penalty_over,
        member_choice=algo.member_choice,
        action_bounds=env_action_bounds(env_id),
        device=device,
    )


def make_logger(cfg: DictConfig, out_dir: str, name: str):
    from torchrl.record.loggers import get_logger

    kwargs = {}
    if cfg.type == "wandb":
        kwargs = {
            "wandb_kwargs": {
                "project": cfg.get("project", "torchrl_maple"),
                "offline": os.environ.get("WANDB_MODE") != "online",
            }
        }
    return get_logger(
        cfg.type, logger_name=os.path.join(out_dir, "logs"), experiment_name=name, **kwargs
    )


def make_trainer(
    cfg: DictConfig, dataset: OfflineDataset, model, env_id: str, out_dir: str, *, logger=None
) -> MapleTrainer:
    """The trainer of ``cfg.algo`` with the standard hooks, wired from the config groups."""
    algo, tcfg = resolve_algo(cfg.algo, env_id, dataset), cfg.trainer
    bounds = env_action_bounds(env_id)
    torch.manual_seed(int(cfg.seed))
    loss = make_loss(algo, tcfg, dataset.observation_dim, dataset.action_dim, bounds)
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
        algo, model, dataset, loss, env_id, tcfg.rollout_batch_size, cfg.get("device", "cpu")
    )
    hooks = [
        HiddenStateRefresh(tcfg.refresh_every),
        Evaluation(
            env_id,
            episodes=tcfg.eval_episodes,
            every=tcfg.eval_every,
            max_steps=tcfg.eval_max_steps,
        ),
        Checkpointing(
            cfg.get("checkpoint_dir") or os.path.join(out_dir, "checkpoints"),
            every=tcfg.checkpoint_every,
            resume=bool(cfg.get("resume", False)),
            config=OmegaConf.to_container(cfg, resolve=True),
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
