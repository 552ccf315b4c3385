"""The run settings every entry point shares: seed, threads, device, precision, switches.

A recipe's ``seed``, ``threads``, ``device``, ``precision`` and on/off switches (``progress``,
``resume``, ...) reach torch, gymnasium or the trainers deep inside a run; a bad one would end
there in a raw traceback, after the dataset was read or the world model trained.
:class:`RunSettings` (and :func:`check_run_settings` for a recipe's other switches) raise
:class:`~torchrl_maple.errors.ConfigError` first, each naming the key, its value and what to
write instead.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from torchrl_maple.configs.base import SectionConfig
from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import _is_int, one_of, positive_int

__all__ = [
    "MAX_SEED",
    "RunSettings",
    "check_bool",
    "check_device",
    "check_precision_setting",
    "check_run_settings",
    "check_seed",
]

RUN_SETTINGS = ("seed", "threads", "device", "precision")
"""The settings :func:`check_run_settings` knows, besides the on/off switches it is given."""

MAX_SEED = 2**32 - 1
"""Largest seed: numpy's ``SeedSequence`` entropy of one 32-bit word."""


def check_bool(key: str, value) -> None:
    """``value`` is ``true`` or ``false`` (hydra reads ``maybe`` as a string)."""
    if not isinstance(value, bool):
        raise ConfigError(key, value, "must be true or false", f"set {key}=true or {key}=false")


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
    """``auto``, ``bf16`` or ``fp32`` (:data:`torchrl_maple.precision.PRECISIONS`)."""
    from torchrl_maple.precision import PRECISIONS

    one_of(key, value, PRECISIONS)


@dataclass
class RunSettings(SectionConfig):
    """A run's seed, torch threads, device, precision and its ``progress`` / ``resume``
    switches (top-level keys of the recipes' configs)."""

    seed: int = 0
    threads: int = 1
    """``torch.set_num_threads``."""
    device: str = "cpu"
    precision: str = "auto"
    """``auto`` (bf16 where the hardware multiplies it natively) | ``bf16`` | ``fp32``."""
    progress: bool = True
    resume: bool = False

    _target_: str = "torchrl_maple.configs.run.RunSettings"

    def check(self) -> None:
        check_seed(self.key("seed"), self.seed)
        positive_int(self.key("threads"), self.threads)
        check_device(self.key("device"), self.device)
        check_precision_setting(self.key("precision"), self.precision)
        for name in ("progress", "resume"):
            check_bool(self.key(name), getattr(self, name))


def check_run_settings(cfg: Mapping, switches: Sequence[str] = ("progress", "resume")) -> None:
    """Those of ``seed``, ``threads``, ``device``, ``precision`` and the boolean ``switches``
    that ``cfg`` has (a missing key is left to its default)."""
    RunSettings.from_config({k: cfg[k] for k in RUN_SETTINGS if k in cfg})
    for name in switches:
        if name in cfg:
            check_bool(name, cfg[name])
