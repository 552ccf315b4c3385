"""``budget=`` on ``recipes/maple.py``: the shared budgets as MAPLE/MOPO trainer settings, by
hydra's own composition.

A budget (``recipes/config/budget``, docs/baselines.md) counts gradient updates; MAPLE and MOPO
count epochs of ``steps_per_epoch`` SAC updates (paper App. B: 1000 epochs x 1000 steps). The
defaults entry ``optional budget_algo: ${budget}/${algo}`` of ``recipes/config/maple.yaml``
composes ``recipes/config/budget_algo/<budget>/<algo>.yaml`` (``# @package _global_``): the
algorithm's share of the budget (``budget.schedule``: updates and evaluation period), its
``trainer.*`` schedule as interpolations of the resolvers below, and its world-model, trainer
and algo entries. The command line is applied after it, so a ``trainer.*`` given there wins;
``budget.updates=N`` (every algorithm's N updates) and ``budget.eval_episodes=K`` enter the
interpolations. The default ``budget=none`` keeps ``trainer.epochs x trainer.steps_per_epoch``
unless ``budget.updates`` is given. :func:`check_budget_run` checks the result before any work:
``trainer.epochs`` and ``budget.updates`` (or ``trainer.eval_episodes`` and
``budget.eval_episodes``) both given on the command line are a conflict, one clear error.

The resolvers never raise (hydra would wrap the error): a value they cannot use leaves the
fallback, and :func:`check_budget_run` names the key. ``import torchrl_maple.cli`` registers
them (every recipe does); do it before composing ``maple.yaml`` with hydra's compose API.
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from torchrl_maple.baselines.budget import check_budget, check_count, maple_schedule
from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import positive_int

__all__ = ["check_budget_run", "epochs_for", "every_for", "first_set", "steps_for"]

_PAIRS = (("updates", "trainer.epochs"), ("eval_episodes", "trainer.eval_episodes"))


def _count(value) -> int | None:
    """``value`` as a count ``>= 1``, else ``None`` (never raises)."""
    try:
        return check_count("value", value)
    except (ConfigError, TypeError, ValueError):
        return None


def first_set(value, fallback):
    """``${first_set:a,b}``: ``a`` unless it is null, else ``b``."""
    return fallback if value is None else value


def steps_for(updates, steps):
    """``${steps_for:updates,steps}``: SAC steps per epoch, ``steps``, or ``updates`` when
    fewer (a budget smaller than one epoch is one epoch of it)."""
    n, s = _count(updates), _count(steps)
    return min(n, s) if n is not None and s is not None else steps


def epochs_for(updates, steps, fallback=None):
    """``${epochs_for:updates,steps[,fallback]}``: epochs of ``steps`` updates that make
    ``updates``; ``fallback`` when ``updates`` is null (or unusable: :func:`check_budget_run`
    names it)."""
    n, s = _count(updates), _count(steps)
    if n is None or s is None:
        return fallback
    return max(1, n // s)


def every_for(eval_every, steps, updates=None):
    """``${every_for:eval_every,steps[,updates]}``: the evaluation period in epochs for one every
    ``eval_every`` updates (at most ``updates``)."""
    e, s, n = _count(eval_every), _count(steps), _count(updates)
    if e is None or s is None:
        return 1
    return max(1, (min(e, n) if n is not None else e) // s)


for _name, _fn in (
    ("first_set", first_set),
    ("steps_for", steps_for),
    ("epochs_for", epochs_for),
    ("every_for", every_for),
):
    if not OmegaConf.has_resolver(_name):
        OmegaConf.register_new_resolver(_name, _fn)


def _given(overrides) -> set[str]:
    """The dotted keys set on the command line (``+a.b=1`` -> ``a.b``)."""
    return {o.lstrip("+~").split("=", 1)[0] for o in overrides}


def check_budget_run(cfg: DictConfig, overrides=()) -> None:
    """The budget of a ``recipes/maple.py`` run, before any work: a model-based ``algo``, the
    budget's counts, no conflict with the command line (``overrides``: hydra's task overrides,
    read, never applied) and a whole number of epochs.

    Raises:
        ConfigError: a model-free ``algo`` (it runs in ``recipes/offline.py``), a bad budget
            value, ``budget.updates`` not a multiple of the steps per epoch, or ``budget.updates``
            together with ``trainer.epochs`` (``budget.eval_episodes`` with
            ``trainer.eval_episodes``).
    """
    from torchrl_maple.algorithms import MODEL_FREE, algorithm_names

    name = str(cfg.algo.name)
    if name in algorithm_names(MODEL_FREE):  # the registry's
        raise ConfigError(
            "algo", name, "is a model-free baseline", f"run recipes/offline.py algo={name}"
        )
    budget = {}
    if cfg.get("budget") is not None:
        budget = OmegaConf.to_container(cfg.budget, resolve=True)
    check_budget(budget)
    schedule = budget.get("schedule") or {}
    for key in ("updates", "eval_every"):
        check_count(f"budget.schedule.{key}", schedule.get(key))
    given = _given(overrides)
    for key, trainer_key in _PAIRS:
        if budget.get(key) is not None and trainer_key in given:
            raise ConfigError(
                trainer_key,
                OmegaConf.select(cfg, trainer_key),
                f"conflicts with budget.{key}={budget[key]} (which sets it)",
                f"give one of {trainer_key} and budget.{key}",
            )
    updates = budget.get("updates") or schedule.get("updates")
    if updates is None or "trainer.epochs" in given:
        return
    steps = OmegaConf.select(cfg, "trainer.steps_per_epoch")
    positive_int("trainer.steps_per_epoch", steps)
    maple_schedule(int(updates), int(steps), int(updates))  # a whole number of epochs
