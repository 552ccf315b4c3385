"""Checks of the run settings every entry point shares, done before any work.

A recipe's ``seed``, ``threads``, ``device``, ``precision`` and on/off switches (``progress``,
``resume``, ...) reach torch, gymnasium or the trainers deep inside a run; a bad one would end
there in a raw traceback, after the dataset was read or the world model trained. These
functions raise :class:`~torchrl_maple.errors.ConfigError` first, each naming the key, its value
and what to write instead. Lists of counts (``seeds``, ``pca_steps``) and names (``tasks``,
``algos``) are checked with :func:`~torchrl_maple.ranges.int_list` and
:func:`~torchrl_maple.ranges.name_list`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import _is_int, int_list, name_list, one_of, positive_int

__all__ = [
    "check_bool",
    "check_device",
    "check_precision_setting",
    "check_run_settings",
    "check_seed",
    "int_list",
    "name_list",
]

RUN_SETTINGS = ("seed", "threads", "device", "precision")
"""The settings :func:`check_run_settings` knows, besides the on/off switches it is given."""


def check_bool(key: str, value) -> None:
    """``value`` is ``true`` or ``false`` (hydra reads ``maybe`` as a string)."""
    if not isinstance(value, bool):
        raise ConfigError(key, value, "must be true or false", f"set {key}=true or {key}=false")


MAX_SEED = 2**32 - 1
"""Largest seed: numpy's ``SeedSequence`` entropy of one 32-bit word."""


def check_seed(key: str, value) -> None:
    """A seed is an integer in ``[0, 2**32 - 1]`` (what numpy's and gymnasium's seeding take)."""
    if not _is_int(value) or not 0 <= value <= MAX_SEED:
        raise ConfigError(
            key, value, f"must be an integer in [0, {MAX_SEED}]", f"set {key}=0 (or another int)"
        )


def check_device(key: str, value) -> None:
    """``value`` names a torch device this machine has: ``cpu``, ``cuda``, ``cuda:1``, ``mps``."""
    import torch

    try:
        device = torch.device(value if isinstance(value, (str, int)) else str(value))
    except (RuntimeError, TypeError, ValueError):
        raise ConfigError(
            key, value, "not a torch device", f"set {key}=cpu (or cuda, cuda:0, mps)"
        ) from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(key, value, "CUDA is not available on this machine", f"{key}=cpu")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise ConfigError(
                key, value, f"this machine has {count} CUDA device(s)", f"{key}=cuda:0"
            )
    elif device.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(key, value, "MPS is not available on this machine", f"{key}=cpu")
    elif device.type not in ("cpu", "cuda", "mps"):
        raise ConfigError(key, value, "unsupported device type", f"{key}=cpu (or cuda)")


def check_precision_setting(key: str, value) -> None:
    """``bf16`` or ``fp32`` (:data:`torchrl_maple.precision.PRECISIONS`)."""
    from torchrl_maple.precision import PRECISIONS

    one_of(key, value, PRECISIONS)


def check_run_settings(cfg: Mapping, switches: Sequence[str] = ("progress", "resume")) -> None:
    """Those of ``seed``, ``threads``, ``device``, ``precision`` and the boolean ``switches``
    that ``cfg`` has (a missing key is left to its default)."""
    if "seed" in cfg:
        check_seed("seed", cfg["seed"])
    if "threads" in cfg:
        positive_int("threads", cfg["threads"])
    if "device" in cfg:
        check_device("device", cfg["device"])
    if "precision" in cfg:
        check_precision_setting("precision", cfg["precision"])
    for name in switches:
        if name in cfg:
            check_bool(name, cfg[name])
