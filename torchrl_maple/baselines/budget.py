"""Compute budgets shared by every algorithm of the benchmark (MAPLE, MOPO and the baselines).

A budget is a mapping (the hydra ``budget`` group)::

    {"name": "cpu", "updates": None, "eval_episodes": None, "dataset_size": 200000,
     "algos": {"default": {"updates": 100000, "eval_every": 5000, "eval_episodes": 10},
               "maple": {"updates": 60000, "steps_per_epoch": 1000, "eval_every": 5000,
                         "trainer": {...}, "world_model": {...}}}}

``updates`` / ``eval_episodes`` at the top, when set, override every algorithm's. An algorithm's
entry is looked up as its name (``mopo_loose``), its stem (``mopo``), then ``default``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

PER_ALGO_KEYS = (
    "updates",
    "eval_every",
    "eval_episodes",
    "eval_max_steps",
    "steps_per_epoch",
    "batch_size",
)


def _entry(algos: Mapping, algo: str) -> dict:
    for key in (algo, algo.split("_")[0], re.sub(r"\d+$", "", algo), "default"):
        if key in algos:
            return dict(algos[key] or {})
    raise ValueError(f"the budget has no entry for algo {algo!r} and no 'default' entry")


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
    algos = budget.get("algos") or {}
    entry = {**dict(algos.get("default") or {}), **_entry(algos, algo)}
    out = {key: entry.get(key) for key in PER_ALGO_KEYS}
    for key in ("updates", "eval_episodes"):
        if budget.get(key) is not None:
            out[key] = budget[key]
    if out["updates"] is None:
        raise ValueError(
            f"budget {budget.get('name')!r} sets no updates for {algo!r}: add budget.updates=N"
        )
    for key in ("updates", "eval_every", "eval_episodes", "steps_per_epoch"):
        value = out[key]
        if value is not None and (int(value) != value or value < 1):
            raise ValueError(f"budget.{key} must be a positive int, got {value!r} for {algo!r}")
        out[key] = None if value is None else int(value)
    out["eval_every"] = out["eval_every"] or out["updates"]
    out["name"] = budget.get("name")
    out["trainer"] = dict(entry.get("trainer") or {})
    out["world_model"] = dict(entry.get("world_model") or {})
    out["algo"] = dict(entry.get("algo") or {})
    out["dataset_size"] = budget.get("dataset_size")
    return out


def maple_schedule(updates: int, steps_per_epoch: int, eval_every: int) -> dict:
    """MAPLE/MOPO epochs for ``updates`` gradient steps: ``epochs x steps_per_epoch = updates``.

    Returns ``{"epochs", "steps_per_epoch", "eval_every"}`` (``eval_every`` in epochs). A budget
    smaller than one epoch becomes one epoch of ``updates`` steps.

    Examples:
        >>> maple_schedule(50000, 1000, 5000)
        {'epochs': 50, 'steps_per_epoch': 1000, 'eval_every': 5}
    """
    if updates < 1 or steps_per_epoch < 1 or eval_every < 1:
        raise ValueError(
            f"need positive updates, steps_per_epoch, eval_every, got "
            f"{updates}, {steps_per_epoch}, {eval_every}"
        )
    if updates < steps_per_epoch:
        steps_per_epoch = updates
    if updates % steps_per_epoch:
        fit = updates // steps_per_epoch * steps_per_epoch
        raise ValueError(
            f"budget.updates={updates} is not a multiple of the {steps_per_epoch} steps per "
            f"epoch of MAPLE/MOPO: use a multiple such as {fit}"
        )
    return {
        "epochs": updates // steps_per_epoch,
        "steps_per_epoch": steps_per_epoch,
        "eval_every": max(1, eval_every // steps_per_epoch),
    }
