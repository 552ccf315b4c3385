"""Build a MAPLE/MOPO run from the typed configs: plain Python, no hydra needed.

:func:`build_maple_trainer` is the one way the recipes (``torchrl_maple.cli.factories``) and
users build a trainer: the loss, the model env (lambda given once, to
:class:`~torchrl_maple.configs.ModelEnvConfig`; the clip bounds derived from it here), the
trainer's settings (H read from the model env's config) and the standard hooks. The
``_make_*`` functions are the configs' ``_target_`` factories (``hydra.utils.instantiate``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import torch

from torchrl_maple.configs.loss import SequenceSACLossConfig
from torchrl_maple.configs.model_env import ModelEnvConfig
from torchrl_maple.configs.run import RunSettings
from torchrl_maple.configs.trainer import MapleTrainerConfig
from torchrl_maple.configs.world_model import WorldModelTrainingConfig
from torchrl_maple.precision import resolve_precision

__all__ = ["build_loss", "build_maple_trainer", "build_model_env", "log_precision"]
log = logging.getLogger(__name__)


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


def build_loss(
    cfg: SequenceSACLossConfig,
    obs_dim: int,
    act_dim: int,
    action_bounds: tuple[float, float] = (-1.0, 1.0),
    precision: str = "auto",
):
    """The :class:`~torchrl_maple.objectives.SequenceSACLoss` of ``cfg``."""
    from torchrl_maple.objectives import make_maple_loss

    return make_maple_loss(
        obs_dim,
        act_dim,
        context=bool(cfg.context),
        hidden_size=cfg.hidden_size,
        context_dim=cfg.context_dim,
        actor_hidden=list(cfg.actor_hidden),
        critic_hidden=list(cfg.critic_hidden),
        action_low=action_bounds[0],
        action_high=action_bounds[1],
        gamma=cfg.gamma,
        alpha_init=cfg.alpha_init,
        target_entropy=cfg.target_entropy,
        precision=precision,
        log_std_head=cfg.log_std_head,
    )


def build_model_env(
    cfg: ModelEnvConfig,
    world_model,
    dataset,
    *,
    batch_size: int,
    env_id: str,
    recurrent_states: Mapping | None = None,
    device="cpu",
    precision: str = "auto",
    name: str = "maple",
):
    """The model env of ``cfg`` over ``world_model`` (an ensemble, a saved model's path, or a
    :class:`~torchrl_maple.envs.MujocoOracle`): it owns lambda, the clip of U, the termination
    rule and the state bounds, and with ``cfg.reward_clip`` the clip of each penalized reward
    to the data's range (derived from its own lambda)."""
    from torchrl_maple.envs import env_action_bounds, make_model_env
    from torchrl_maple.envs.oracle_env import MujocoOracle, make_oracle_env
    from torchrl_maple.objectives import penalized_reward_bounds

    reward_bounds = None
    if cfg.reward_clip:
        reward_bounds = penalized_reward_bounds(
            dataset.data["next", "reward"], cfg.penalty_coef, cfg.penalty_clip
        )
        log.info("%s: imagined rewards clipped to [%.2f, %.2f]", name, *reward_bounds)
    if isinstance(world_model, MujocoOracle):  # world_model=oracle: the simulator, no penalty
        log.info("%s: oracle dynamics, penalty 0 (penalty_coef unused)", name)
        return make_oracle_env(
            dataset,
            batch_size=batch_size,
            oracle=world_model,
            recurrent_states=recurrent_states,
            reward_bounds=reward_bounds,
            action_bounds=env_action_bounds(env_id),
            device=device,
        )
    return make_model_env(
        world_model,
        dataset,
        batch_size=batch_size,
        recurrent_states=recurrent_states,
        termination=cfg.check_termination(env_id),
        penalty_coef=cfg.penalty_coef,
        penalty_clip=cfg.penalty_clip,
        reward_bounds=reward_bounds,
        penalty_over=cfg.penalty_over,
        member_choice=cfg.member_choice,
        action_bounds=env_action_bounds(env_id),
        device=device,
        precision=precision,
    )


def build_maple_trainer(
    dataset,
    world_model,
    env_id: str,
    *,
    model_env: ModelEnvConfig | None = None,
    loss: SequenceSACLossConfig | None = None,
    trainer: MapleTrainerConfig | None = None,
    settings: RunSettings | None = None,
    output_dir: str | os.PathLike | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
    run_config: dict | None = None,
    hooks: Iterable | None = None,
    logger=None,
    name: str | None = None,
):
    """A :class:`~torchrl_maple.trainers.MapleTrainer` from the typed configs.

    Args:
        dataset: the offline data (:func:`~torchrl_maple.data.read_d4rl`).
        world_model: a trained ensemble, a saved world model's path, or the oracle.
        env_id: the env the policy is deployed in (evaluation, action bounds, termination).
        model_env: H, lambda, the clip of U, termination and the two clips
            (default: MAPLE's).
        loss: the networks and the SAC terms (default: MAPLE's).
        trainer: batches, schedule, evaluation and checkpoint settings (default: the paper's).
        settings: seed, device, precision, progress, resume.
        output_dir: where ``summary.json`` (and, by default, ``checkpoints/``) go.
        checkpoint_dir: the checkpoints' folder (default ``output_dir/checkpoints``; no
            checkpoints without either).
        run_config: the config the checkpoints keep (a resume compares it).
        hooks: ``None``: hidden-state refresh, evaluation and checkpointing from ``trainer``;
            else these hook objects.
        logger: a TorchRL logger for every epoch metric.
        name: the algorithm's name in the logs (default ``maple`` / ``mopo``).
    """
    from torchrl_maple.data import dataset_reference
    from torchrl_maple.envs import env_action_bounds
    from torchrl_maple.envs.penalty_check import data_penalty_check
    from torchrl_maple.envs.penalty_check import describe as describe_penalty_check
    from torchrl_maple.evaluation import gym_env_factory
    from torchrl_maple.objectives import q_target_bounds
    from torchrl_maple.trainers import (
        Checkpointing,
        Evaluation,
        HiddenStateRefresh,
        LogMetrics,
        MapleConfig,
        MapleTrainer,
    )

    model_env = model_env or ModelEnvConfig()
    loss_cfg = loss or SequenceSACLossConfig()
    tcfg = trainer or MapleTrainerConfig()
    settings = settings or RunSettings()
    name = name or ("maple" if loss_cfg.context else "mopo")
    log.info("%s: H = %s, lambda = %s", name, model_env.horizon, model_env.penalty_coef)
    bounds = env_action_bounds(env_id)
    torch.manual_seed(int(settings.seed))
    log_precision(settings.precision, settings.device, name)
    sac = build_loss(
        loss_cfg, dataset.observation_dim, dataset.action_dim, bounds, settings.precision
    )
    if model_env.q_target_clip:  # the critics' clip, from the model env's own lambda
        low, high = q_target_bounds(
            dataset.data["next", "reward"],
            loss_cfg.gamma,
            model_env.penalty_coef,
            model_env.penalty_clip,
        )
        sac.set_q_target_bounds((low, high))
        log.info("%s: TD targets clamped to [%.1f, %.1f]", name, low, high)
    config = MapleConfig(
        horizon=int(model_env.horizon),
        rollout_batch_size=tcfg.rollout_batch_size,
        model_pool_size=tcfg.model_pool_size,
        batch_size=tcfg.batch_size,
        real_ratio=tcfg.real_ratio,
        lr=tcfg.lr,
        tau=tcfg.tau,
        steps_per_epoch=tcfg.steps_per_epoch,
        epochs=tcfg.epochs,
        seed=int(settings.seed),
    )
    env = build_model_env(
        model_env,
        world_model,
        dataset,
        batch_size=tcfg.rollout_batch_size,
        env_id=env_id,
        recurrent_states=sac.recurrent_states,
        device=settings.device,
        precision=settings.precision,
        name=name,
    )
    info, warning = describe_penalty_check(data_penalty_check(env, dataset), name, env_id)
    log.info(info)
    if warning:
        log.warning(warning)
    if hooks is None:
        hooks = [
            HiddenStateRefresh(tcfg.refresh_every),
            Evaluation(
                gym_env_factory(env_id, num_envs=tcfg.eval_episodes),
                episodes=tcfg.eval_episodes,
                every=tcfg.eval_every,
                max_steps=tcfg.eval_max_steps,
                score_reference=dataset_reference(dataset.metadata),
            ),
        ]
        if checkpoint_dir is None and output_dir is not None:
            checkpoint_dir = Path(output_dir) / "checkpoints"
        if checkpoint_dir is not None:
            hooks.append(
                Checkpointing(
                    os.fspath(checkpoint_dir),
                    every=tcfg.checkpoint_every,
                    resume=bool(settings.resume),
                    config=run_config,
                )
            )
    hooks = list(hooks)
    if logger is not None:
        hooks.append(LogMetrics(logger))
    return MapleTrainer(
        dataset,
        env,
        sac,
        config,
        hooks=hooks,
        output_dir=None if output_dir is None else os.fspath(output_dir),
        progress=bool(settings.progress),
    )


# --------------------------------------------------------------------------- _target_ factories
def _make_maple_trainer(dataset, world_model, env_id, **kwargs):
    """``instantiate(MapleTrainerConfig(...), _partial_=True)(dataset, world_model, env_id,
    model_env=..., loss=..., settings=...)``: the trainer's fields plus
    :func:`build_maple_trainer`'s arguments (objects such as the dataset are passed to the
    partial, not through hydra, which would turn them into configs)."""
    fields = set(MapleTrainerConfig.field_names())
    trainer = MapleTrainerConfig(**{k: kwargs.pop(k) for k in list(kwargs) if k in fields})
    for key, kind in (
        ("model_env", ModelEnvConfig),
        ("loss", SequenceSACLossConfig),
        ("settings", RunSettings),
    ):
        kwargs[key] = _as_config(kind, kwargs.get(key))
    return build_maple_trainer(dataset, world_model, env_id, trainer=trainer, **kwargs)


def _as_config(kind, value):
    """``value`` as a ``kind`` (given as a mapping, or a hydra node with ``_recursive_=False``)."""
    if value is None or isinstance(value, kind):
        return value
    from omegaconf import OmegaConf

    if OmegaConf.is_config(value):
        value = OmegaConf.to_container(value, resolve=True)
    return kind(**{k: v for k, v in dict(value).items() if not k.startswith("_")})


def _make_loss(*, obs_dim, act_dim, action_bounds=(-1.0, 1.0), precision="auto", **fields):
    return build_loss(SequenceSACLossConfig(**fields), obs_dim, act_dim, action_bounds, precision)


def _make_model_env(*, world_model, dataset, batch_size, env_id, **kwargs):
    names = set(ModelEnvConfig.field_names())
    cfg = ModelEnvConfig(**{k: kwargs.pop(k) for k in list(kwargs) if k in names})
    return build_model_env(
        cfg, world_model, dataset, batch_size=batch_size, env_id=env_id, **kwargs
    )


def _make_world_model(*, dataset, seed: int = 0, device="cpu", **fields):
    """Load ``path``, or train the ensemble on ``dataset`` (nothing saved): ``(model, report)``."""
    from torchrl_maple.world_model.training import load_world_model, train_world_model

    cfg = WorldModelTrainingConfig(**fields)
    if cfg.path:
        return load_world_model(cfg.path, dataset, device=device), {"path": cfg.path}
    return train_world_model(
        dataset,
        **cfg.training_kwargs(),
        seed=seed,
        device=device,
        max_seconds=cfg.max_seconds,
        checkpoint=None,
        progress=False,
    )
