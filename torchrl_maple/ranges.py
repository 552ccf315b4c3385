"""Range checks of settings: counts, numbers in an interval, names of a set, lists of them.

The primitives every config check is built of, each raising
:class:`~torchrl_maple.errors.ConfigError` (or :class:`~torchrl_maple.errors.UnknownNameError`)
naming the entry (``trainer.batch_size=0``) and the fix. This module imports only
:mod:`torchrl_maple.errors`, so any layer may use it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from torchrl_maple.errors import ConfigError, UnknownNameError


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def is_finite_number(value) -> bool:
    """A finite int or float (numpy's too), not a bool."""
    numeric = (int, float, np.integer, np.floating)
    return isinstance(value, numeric) and not isinstance(value, bool) and math.isfinite(value)


UPPER_BOUNDS = {
    "batch_size": 65_536,
    "rollout_batch_size": 4_000_000,
    "model_pool_size": 100_000_000,
    "eval_episodes": 1000,
    "episodes": 1000,
    "num_members": 1000,
    "threads": 1024,
    "n_jobs": 1024,
}
"""Largest value of a count the code can run, by the key's last part (``trainer.batch_size``):
a batch, the vectorised evaluation envs (one per episode) or an ensemble above it would exhaust
memory at start-up or at the first update (``batch_size=1e9`` asks for ~44 GB)."""


def upper_bound(key: str) -> int | None:
    """:data:`UPPER_BOUNDS` of ``key``'s last dotted part, ``None`` where there is none."""
    return UPPER_BOUNDS.get(str(key).rsplit(".", 1)[-1])


def positive_int(
    key: str, value, *, optional: bool = False, minimum: int = 1, maximum: int | None = None
) -> None:
    """``value`` is an int in ``[minimum, maximum]`` (``None`` allowed with ``optional``);
    ``maximum`` defaults to :func:`upper_bound` of ``key``."""
    if optional and value is None:
        return
    maximum = upper_bound(key) if maximum is None else maximum
    if not _is_int(value) or value < minimum or (maximum is not None and value > maximum):
        span = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ConfigError(key, value, f"must be an integer {span}", f"set {key}=<int {span}>")


def check_interval(name: str, bounds) -> tuple[float, float] | None:
    """``bounds`` is ``None`` or ``(low, high)`` with ``low < high`` (no NaN); returns floats."""
    if bounds is None:
        return None
    try:
        low, high = (float(b) for b in bounds)
    except (TypeError, ValueError):
        low = high = math.nan
    if not low < high:  # also NaN
        raise ConfigError(
            name, bounds, "must be (low, high) with low < high", f"e.g. {name}=(-1.0, 1.0)"
        )
    return low, high


def number_in(
    key: str,
    value,
    low: float | None = None,
    high: float | None = None,
    *,
    open_low: bool = False,
    optional: bool = False,
) -> None:
    """``value`` is a finite number in ``[low, high]`` (``(low, high]`` with ``open_low``)."""
    if optional and value is None:
        return
    if not is_finite_number(value):
        raise ConfigError(key, value, "must be a finite number", f"set {key}=<number>")
    too_low = low is not None and (value <= low if open_low else value < low)
    if too_low or (high is not None and value > high):
        left = "(" if open_low else "["
        span = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}]"
        raise ConfigError(key, value, f"must be in {span}", f"set {key} inside {span}")


def one_of(key: str, value, choices, *, optional: bool = False) -> None:
    """``value`` is one of ``choices`` (an :class:`UnknownNameError` naming them otherwise)."""
    if optional and value is None:
        return
    if value not in choices:
        first = next((c for c in choices if c is not None), None)
        fix = None if first is None else f"set {key}={first}"
        raise UnknownNameError(key, value, f"unknown; choose one of {list(choices)}", fix)


def int_list(
    key: str,
    value,
    *,
    minimum: int = 0,
    maximum: int | None = None,
    unique: bool = True,
    example: str | None = None,
) -> list[int]:
    """A non-empty list of integers in ``[minimum, maximum]``, without repeats (``unique``)."""
    example = example or f"{key}=[{minimum},{minimum + 1}]"
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
        raise ConfigError(key, value, "must be a non-empty list of integers", example)
    for item in value:
        if not _is_int(item) or item < minimum or (maximum is not None and item > maximum):
            span = f"[{minimum}, {'inf' if maximum is None else maximum}]"
            raise ConfigError(key, list(value), f"{item!r} is not an integer in {span}", example)
    _no_repeats(key, value, unique)
    return [int(v) for v in value]


def name_list(key: str, value, choices: Sequence[str] | None = None, example: str = "") -> list:
    """A non-empty list of names (of ``choices`` when given), without repeats."""
    fix = example or (f"{key}=[{','.join(map(str, list(choices)[:2]))}]" if choices else None)
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
        raise ConfigError(key, value, "must be a non-empty list", fix)
    if choices is not None:
        bad = [v for v in value if v not in choices]
        if bad:
            raise UnknownNameError(
                key, list(value), f"unknown {bad}; choose from {list(choices)}", fix
            )
    _no_repeats(key, value, True)
    return list(value)


def comma_names(flag: str, value: str, choices: Sequence[str]) -> list[str]:
    """A command line's comma-separated names (``--algos iql,bc``), each of ``choices`` once."""
    names = [n.strip() for n in str(value).split(",")]
    return name_list(flag, names, choices, f"a comma-separated subset of {','.join(choices)}")


def _no_repeats(key: str, value, unique: bool) -> None:
    seen = [v for i, v in enumerate(value) if v in list(value)[:i]]
    if unique and seen:
        raise ConfigError(
            key, list(value), f"names {seen[0]!r} more than once", "list each entry once"
        )


def layer_widths(key: str, value, example: str | None = None) -> list[int]:
    """A network's hidden widths: a non-empty list of integers ``>= 1`` (repeats allowed)."""
    return int_list(key, value, minimum=1, unique=False, example=example or f"{key}=[256,256]")
