"""A clean console: one known MuJoCo deprecation silenced, log lines that respect tqdm bars.

MuJoCo >= 3.3 compiles gymnasium's ``half_cheetah.xml`` (``<compiler settotalmass="14"/>``)
with ``WARNING: compiler attribute 'settotalmass' is deprecated ...``. The message does not go
through Python's :mod:`warnings` (``-W error`` does not see it): MuJoCo's C function
``mju_warning`` prints it to stdout, once per env creation, dozens of times per run.
:func:`silence_mujoco_settotalmass` installs a ``mju_user_warning`` callback that drops exactly
that message and hands every other MuJoCo warning on (to the callback installed before, or to
the ``torchrl_maple.mujoco`` logger, printed as MuJoCo prints it). ``import torchrl_maple``
installs it.

:func:`tqdm_logging` routes the standard handlers of the root and ``torchrl`` loggers through
``tqdm.write`` while a progress bar runs, so an INFO line never breaks a bar. With
``quiet_torchrl=True`` (the recipes) torchrl's own console shows warnings and errors only, since
its INFO lines (``Initialized LazyTensorStorage``, ``check_env_specs succeeded!`` at every
evaluation env) repeat many times per run; torchrl's ``RL_LOGGING_LEVEL`` variable, when set,
wins.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator

__all__ = ["SILENCED_MUJOCO_WARNINGS", "silence_mujoco_settotalmass", "tqdm_logging"]

SILENCED_MUJOCO_WARNINGS = ("compiler attribute 'settotalmass' is deprecated",)
mujoco_log = logging.getLogger("torchrl_maple.mujoco")


class _MujocoWarningFilter:
    """``mju_user_warning``: drop the silenced messages, pass the others on."""

    def __init__(self, previous):
        self.previous = previous

    def __call__(self, message: str) -> None:
        if any(text in message for text in SILENCED_MUJOCO_WARNINGS):
            return
        if self.previous is not None:
            self.previous(message)
        else:
            mujoco_log.warning("WARNING: %s", message)


def silence_mujoco_settotalmass() -> bool:
    """Install the filter of :data:`SILENCED_MUJOCO_WARNINGS` (idempotent).

    Returns ``False`` when MuJoCo is not installed.

    Examples:
        >>> silence_mujoco_settotalmass()
        True
    """
    try:
        import mujoco
    except ImportError:  # pragma: no cover - mujoco is a dependency
        return False
    current = mujoco.get_mju_user_warning()
    if not isinstance(current, _MujocoWarningFilter):
        mujoco.set_mju_user_warning(_MujocoWarningFilter(current))
    return True


class _TqdmHandler(logging.StreamHandler):
    """A console handler that writes with ``tqdm.write`` (the bars are redrawn below)."""

    def emit(self, record: logging.LogRecord) -> None:
        from tqdm import tqdm

        try:
            tqdm.write(self.format(record), file=self.stream)
        except Exception:  # noqa: BLE001 - logging must never raise
            self.handleError(record)


def _console_level(logger: logging.Logger, level: int, quiet_torchrl: bool) -> int:
    """The new handler's level: torchrl's raised to WARNING when asked, unless the user chose."""
    if quiet_torchrl and logger.name == "torchrl" and "RL_LOGGING_LEVEL" not in os.environ:
        return max(level, logging.WARNING)
    return level


def _is_console(handler: logging.Handler) -> bool:
    return isinstance(handler, logging.StreamHandler) and not isinstance(
        handler, (logging.FileHandler, _TqdmHandler)
    )


@contextlib.contextmanager
def tqdm_logging(*names: str, quiet_torchrl: bool = False) -> Iterator[None]:
    """Inside the block, the console handlers of root, ``torchrl`` and ``names`` use tqdm.write.

    Every stream handler that is not a file handler is swapped for one with the same stream,
    level, formatter and filters, and put back at the end.

    Examples:
        >>> with tqdm_logging():
        ...     logging.getLogger("torchrl").info("does not break a bar")
    """
    loggers = [logging.getLogger(), logging.getLogger("torchrl")]
    loggers += [logging.getLogger(name) for name in names]
    swapped = []
    for logger in loggers:
        for old in [h for h in logger.handlers if _is_console(h)]:
            new = _TqdmHandler(old.stream)
            new.setLevel(_console_level(logger, old.level, quiet_torchrl))
            new.setFormatter(old.formatter)
            new.filters = list(old.filters)
            logger.removeHandler(old)
            logger.addHandler(new)
            swapped.append((logger, old, new))
    try:
        yield
    finally:
        for logger, old, new in swapped:
            logger.removeHandler(new)
            logger.addHandler(old)
