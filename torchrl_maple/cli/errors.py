"""One clear message for a user's mistake in a command-line entry point.

:func:`user_errors` wraps a recipe's main function (inside ``@hydra.main``): a
:class:`~torchrl_maple.errors.MapleError` (bad dataset, config, checkpoint, non-finite training)
becomes one line on stderr, ``error: <what, value, fix>``, and exit status 2, with no traceback.
``TORCHRL_MAPLE_DEBUG=1`` re-raises the error instead, traceback included. Other exceptions are
bugs and keep their traceback.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable

from torchrl_maple.errors import MapleError

DEBUG_ENV = "TORCHRL_MAPLE_DEBUG"
EXIT_USER_ERROR = 2


def debug_enabled() -> bool:
    """``TORCHRL_MAPLE_DEBUG`` is set to anything but ``""``, ``0`` or ``false``."""
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def user_errors(fn: Callable) -> Callable:
    """Decorator: report a :class:`MapleError` raised by ``fn`` as one line, exit status 2.

    Examples:
        >>> @user_errors
        ... def main():
        ...     raise MapleError("trainer.epochs=-1: must be an integer >= 1")
        >>> try:
        ...     main()
        ... except SystemExit as exit_:
        ...     print(exit_.code)
        2
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except MapleError as err:
            if debug_enabled():
                raise
            sys.stderr.write(f"error: {err}\n(set {DEBUG_ENV}=1 to see the traceback)\n")
            sys.stderr.flush()
            raise SystemExit(EXIT_USER_ERROR) from None

    return wrapper
