"""``budget=`` on ``recipes/maple.py``: the shared budgets as MAPLE/MOPO trainer settings.

A budget (``recipes/config/budget``, docs/baselines.md) counts gradient updates; MAPLE and MOPO
count epochs of ``steps_per_epoch`` SAC updates (paper App. B: 1000 epochs x 1000 steps). The
default ``budget=none`` sets nothing: the run is ``trainer.epochs x trainer.steps_per_epoch``
as configured, but ``budget.updates=N`` (N updates, as ``N / trainer.steps_per_epoch`` epochs)
and ``budget.eval_episodes=K`` still apply. A budget group (``smoke``, ``cpu``, ``paper``) also
sets its own steps per epoch, evaluation cadence, batch and trainer / world-model / algo
entries. A ``trainer.*`` given on the command line wins over the budget, except that
``trainer.epochs`` and ``budget.updates`` (or ``trainer.eval_episodes`` and
``budget.eval_episodes``) together are a conflict: one clear error.
"""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig, OmegaConf

from torchrl_maple.baselines import BASELINES, maple_schedule, resolve_budget
from torchrl_maple.baselines.budget import check_budget, check_count
from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import positive_int

__all__ = ["apply_budget"]

_UNSET = object()
_PAIRS = (("updates", "trainer.epochs"), ("eval_episodes", "trainer.eval_episodes"))


def _given(overrides: Sequence[str]) -> set[str]:
    """The dotted keys set on the command line (``+a.b=1`` -> ``a.b``)."""
    return {o.lstrip("+~").split("=", 1)[0] for o in overrides}


def _check_conflicts(cfg: DictConfig, budget: dict, given: set[str]) -> None:
    for key, trainer_key in _PAIRS:
        if budget.get(key) is not None and trainer_key in given:
            raise ConfigError(
                trainer_key,
                OmegaConf.select(cfg, trainer_key),
                f"conflicts with budget.{key}={budget[key]} (which sets it)",
                f"give one of {trainer_key} and budget.{key}",
            )


def _trainer_schedule(cfg: DictConfig, budget: dict) -> dict:
    """``budget=none``: ``budget.updates`` as epochs of ``trainer.steps_per_epoch`` (the
    evaluation every ``trainer.eval_every`` epochs), ``budget.eval_episodes`` as is."""
    trainer = {}
    updates = check_count("budget.updates", budget.get("updates"))
    if updates is not None:
        steps, every = cfg.trainer.steps_per_epoch, cfg.trainer.eval_every
        positive_int("trainer.steps_per_epoch", steps)
        positive_int("trainer.eval_every", every)
        trainer.update(maple_schedule(updates, steps, every * steps))
    episodes = check_count("budget.eval_episodes", budget.get("eval_episodes"))
    if episodes is not None:
        trainer["eval_episodes"] = episodes
    return {"trainer": trainer}


def _group_schedule(cfg: DictConfig, budget: dict, given: set[str]) -> dict:
    """A budget group: its schedule, batch and trainer / world-model / algo entries."""
    b = resolve_budget(budget, cfg.algo.name)
    steps = b["steps_per_epoch"] or cfg.trainer.steps_per_epoch
    if "trainer.steps_per_epoch" in given:
        steps = cfg.trainer.steps_per_epoch
    positive_int("trainer.steps_per_epoch", steps)
    trainer = {**b["trainer"], **maple_schedule(b["updates"], steps, b["eval_every"])}
    for key in ("eval_episodes", "eval_max_steps", "batch_size"):
        if b[key] is not None:
            trainer[key] = b[key]
    patch = {"trainer": trainer, "algo": b["algo"]}
    if not cfg.world_model.get("path"):
        patch["world_model"] = b["world_model"]
    return patch


def apply_budget(cfg: DictConfig, overrides: Sequence[str] = ()) -> DictConfig:
    """``cfg`` with the budget's settings; the command line's ``a.b=v`` overrides still win.

    Raises:
        ConfigError: a model-free ``algo`` (it runs in ``recipes/offline.py``), a bad budget
            value, or ``budget.updates`` together with ``trainer.epochs``.
    """
    name = cfg.algo.name
    if name in BASELINES:
        raise ConfigError(
            "algo", name, "is a model-free baseline", f"run recipes/offline.py algo={name}"
        )
    budget = {}
    if cfg.get("budget") is not None:
        budget = OmegaConf.to_container(cfg.budget, resolve=True)
    given = _given(overrides)
    check_budget(budget)
    _check_conflicts(cfg, budget, given)
    if budget.get("algos"):
        patch = _group_schedule(cfg, budget, given)
    else:
        patch = _trainer_schedule(cfg, budget)
    out = OmegaConf.merge(cfg, patch)
    for key in sorted(given):  # the command line wins, with the values as hydra parsed them
        if "." in key and not key.startswith(("hydra.", "budget.")):
            value = OmegaConf.select(cfg, key, default=_UNSET)
            if value is not _UNSET:
                OmegaConf.update(out, key, value, merge=False)
    return out
