"""The ``logger`` config group: a TorchRL logger into ``<run dir>/logs``, checked at start-up.

``logger=csv`` (default, no extra dependency), ``logger=tensorboard``, ``logger=wandb`` or
``logger=mlflow``. :func:`require_logger` runs before any data is read or collected: a
missing optional package fails at once with one line naming the extra to install.
"""

from __future__ import annotations

import importlib.util
import os

from omegaconf import DictConfig

from torchrl_maple.errors import UnknownNameError

__all__ = ["MissingExtraError", "LOGGER_EXTRAS", "require_logger", "make_logger"]

# logger type -> (module it needs, the pyproject extra that installs it)
LOGGER_EXTRAS = {
    "tensorboard": ("tensorboard", "tensorboard"),
    "wandb": ("wandb", "wandb"),
    "mlflow": ("mlflow", "mlflow"),
}


class MissingExtraError(ImportError):
    """An optional dependency of the chosen config is not installed (one-line message)."""


def require_logger(logger_type: str) -> None:
    """Raise :class:`MissingExtraError` if ``logger_type`` needs a package that is missing.

    Examples:
        >>> require_logger("csv")  # TorchRL's CSVLogger needs nothing else
        >>> require_logger("nope")
        Traceback (most recent call last):
        ...
        torchrl_maple.errors.UnknownNameError: logger='nope': unknown logger. Fix: choose ...
    """
    if logger_type == "csv":
        return
    if logger_type not in LOGGER_EXTRAS:
        choices = ", ".join(f"logger={t}" for t in ["csv", *sorted(LOGGER_EXTRAS)])
        raise UnknownNameError("logger", logger_type, "unknown logger", f"choose {choices}")
    module, extra = LOGGER_EXTRAS[logger_type]
    if importlib.util.find_spec(module) is None:
        raise MissingExtraError(
            f"logger={logger_type!r}: needs the '{module}' package, which is not installed. "
            f"Fix: pip install torchrl_maple[{extra}] (or choose logger=csv)"
        )


def make_logger(cfg: DictConfig, out_dir: str, name: str):
    """The TorchRL logger of the ``logger`` group (``cfg.type``) writing into ``out_dir/logs``."""
    from torchrl.record.loggers import get_logger

    require_logger(cfg.type)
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
