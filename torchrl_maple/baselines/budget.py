"""Compute budgets shared by every algorithm of the benchmark (MAPLE, MOPO and the baselines).

A budget is a mapping (the hydra ``budget`` group)::

    {"name": "cpu", "updates": None, "eval_episodes": None, "dataset_size": 200000,
     "algos": {"default": {"updates": 50000, "eval_every": 5000, "eval_episodes": 10},
               "cql": {"updates": 20000, "eval_every": 2500, "eval_episodes": 10}}}

``updates`` / ``eval_episodes`` at the top, when set, override every algorithm's. A baseline's
entry (``recipes/offline.py``) is looked up as its name, its stem, then ``default``. MAPLE and
MOPO get theirs by hydra's composition instead (``recipes/config/budget_algo/<budget>/<algo>.yaml``:
``budget.schedule`` and the ``trainer.*`` schedule, :mod:`torchrl_maple.cli.budgets`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import upper_bound

PER_ALGO_KEYS = (
    "updates",
    "eval_every",
    "eval_episodes",
    "eval_max_steps",
    "steps_per_epoch",
    "batch_size",
)


def _entry_key(algos: Mapping, algo: str) -> str | None:
    """The entry of ``algo`` in ``algos``: its name, its stem, then ``default``."""
    for key in (algo, algo.split("_")[0], re.sub(r"\d+$", "", algo), "default"):
        if key in algos:
            return key
    return None


def check_count(key: str, value) -> int | None:
    """A count of the budget: ``None`` or a whole number ``>= 1`` (``2e4`` reads as 20000)."""
    if value is None:
        return None
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not math.isfinite(value) or int(value) != value or value < 1:
        raise ConfigError(key, value, "must be an integer >= 1", f"set {key}=<int> (or null)")
    high = upper_bound(key)
    if high is not None and value > high:
        raise ConfigError(key, value, f"must be in [1, {high}]", f"set {key}=<int <= {high}>")
    return int(value)


def check_budget(budget: Mapping) -> None:
    """Every entry of a budget, whichever algorithm runs: the top-level counts and
    ``dataset_size``, each algorithm's counts and its ``trainer`` / ``world_model`` / ``algo``
    overrides (checked by the typed configs, :func:`~torchrl_maple.configs.maple_configs`)."""
    from torchrl_maple.configs import (
        MapleTrainerConfig,
        ModelEnvConfig,
        SequenceSACLossConfig,
        WorldModelTrainingConfig,
    )

    for key in ("updates", "eval_episodes", "dataset_size"):
        check_count(f"budget.{key}", budget.get(key))
    algos = budget.get("algos") or {}
    if not isinstance(algos, Mapping):
        raise ConfigError("budget.algos", algos, "must be a mapping algo -> entry", "or {}")
    for name, entry in algos.items():
        where = f"budget.algos.{name}"
        entry = entry or {}
        for key in PER_ALGO_KEYS:
            check_count(f"{where}.{key}", entry.get(key))
        prefixes = {s: f"{where}.{s}" for s in ("trainer", "world_model", "algo")}
        sections = {s: entry.get(s) or {} for s in prefixes}
        for part in (
            MapleTrainerConfig,
            SequenceSACLossConfig,
            WorldModelTrainingConfig,
            ModelEnvConfig,
        ):
            part.from_config(sections, prefixes)


def resolve_budget(budget: Mapping, algo: str) -> dict:
    """The budget of ``algo``: ``{name, updates, eval_every, eval_episodes, eval_max_steps,
    steps_per_epoch, batch_size, trainer, world_model, algo, dataset_size}`` (``None`` where
    the budget is silent; ``trainer``, ``world_model`` and ``algo`` are config overrides).

    Examples:
        >>> b = {"name": "x", "updates": 300, "algos": {"default": {"updates": 9, "eval_every": 5}}}
        >>> r = resolve_budget(b, "iql")
        >>> r["updates"], r["eval_every"], r["eval_episodes"]
        (300, 5, None)
    """
    check_budget(budget)
    algos = budget.get("algos") or {}
    name = _entry_key(algos, algo)
    if algos and name is None:
        raise ConfigError(
            "budget.algos",
            sorted(algos),
            f"budget={budget.get('name') or 'none'} has no entry for {algo!r} and no 'default'",
            f"add budget.algos.default (or budget.algos.{algo})",
        )
    entry = {**dict(algos.get("default") or {}), **dict(algos.get(name) or {})} if algos else {}
    out = {}
    for key in PER_ALGO_KEYS:
        top = key in ("updates", "eval_episodes") and budget.get(key) is not None
        source = name if key in (algos.get(name) or {}) else "default"
        where = f"budget.{key}" if top else f"budget.algos.{source}.{key}"
        out[key] = check_count(where, budget[key] if top else entry.get(key))
    if out["updates"] is None:
        raise ConfigError(
            "budget.updates",
            None,
            f"budget={budget.get('name') or 'none'} sets no gradient steps for algo {algo!r}",
            "add budget.updates=N (or choose budget=smoke|cpu|paper)",
        )
    out["eval_every"] = min(out["eval_every"] or out["updates"], out["updates"])
    _check_eval_period(out, algo)
    out["name"] = budget.get("name")
    out["trainer"] = dict(entry.get("trainer") or {})
    out["world_model"] = dict(entry.get("world_model") or {})
    out["algo"] = dict(entry.get("algo") or {})
    out["dataset_size"] = budget.get("dataset_size")
    return out


def _check_eval_period(out: dict, algo: str) -> None:
    """A baseline (no ``steps_per_epoch``) evaluates every ``eval_every`` of its ``updates``."""
    updates, every = out["updates"], out["eval_every"]
    if out["steps_per_epoch"] is None and updates % every:
        raise ConfigError(
            "budget.updates",
            updates,
            f"not a multiple of {algo}'s evaluation period eval_every={every}",
            f"use a multiple such as budget.updates={max(updates // every, 1) * every}",
        )


def maple_schedule(updates: int, steps_per_epoch: int, eval_every: int) -> dict:
    """MAPLE/MOPO epochs for ``updates`` gradient steps: ``epochs x steps_per_epoch = updates``.

    Returns ``{"epochs", "steps_per_epoch", "eval_every"}`` (``eval_every`` in epochs). A budget
    smaller than one epoch becomes one epoch of ``updates`` steps.

    Examples:
        >>> maple_schedule(50000, 1000, 5000)
        {'epochs': 50, 'steps_per_epoch': 1000, 'eval_every': 5}
    """
    for key, value in (
        ("budget.updates", updates),
        ("trainer.steps_per_epoch", steps_per_epoch),
        ("budget.eval_every", eval_every),
    ):
        check_count(key, value)
    if updates < steps_per_epoch:
        steps_per_epoch = updates
    if updates % steps_per_epoch:
        fit = updates // steps_per_epoch * steps_per_epoch
        raise ConfigError(
            "budget.updates",
            updates,
            f"not a multiple of the {steps_per_epoch} steps per epoch of MAPLE/MOPO",
            f"use a multiple such as budget.updates={fit or steps_per_epoch} (or set "
            "trainer.steps_per_epoch to a divisor of it)",
        )
    return {
        "epochs": updates // steps_per_epoch,
        "steps_per_epoch": steps_per_epoch,
        "eval_every": max(1, eval_every // steps_per_epoch),
    }
