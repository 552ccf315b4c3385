"""``@recipe(name)``: hydra's ``main`` for ``recipes/<name>.py``, with a clean console.

Every recipe has the same output layout (``recipes/config/hydra/output/recipe.yaml``)::

    outputs/<recipe>/<YYYY-mm-dd_HH-MM-SS>/        (multirun/<recipe>/<time>/<job number>/)
        .hydra/{config,hydra,overrides}.yaml      the composed config, as the run used it
        <recipe>.log                              the log lines of the console
        logs/                                     the TorchRL logger (logger=csv|tensorboard|...)
        summary.json                              the result (strict JSON)
        ...                                       the recipe's own files (world_model.pt, ...)

The wrapper checks the chosen logger's optional package before anything else runs (one line
naming the extra to install), reports a user's mistake (a ``MapleError``) as one line with exit
status 2 and no traceback (:func:`~torchrl_maple.cli.errors.user_errors`), routes log lines
through ``tqdm.write`` so that they never break a progress bar, and gives ``--help`` a list of
the recipe's own config groups only. Command-line overrides that do not compose (a key not in
the config, an unknown group option) are one line with exit status 2 too: hydra's own error of
its one composition of the run, caught before the recipe starts.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_maple.allocator import keep_freed_memory
from torchrl_maple.cli.errors import EXIT_USER_ERROR, user_errors
from torchrl_maple.cli.loggers import MissingExtraError, require_logger
from torchrl_maple.cli.sweep_job import (
    SWEEP_RECIPES,
    prepare_sweep_job,
    sweep_subdir,
)
from torchrl_maple.console import tqdm_logging

__all__ = ["override_error", "recipe", "recipe_groups"]
_EXTRA_GROUPS: list[str] = []  # groups a recipe takes with `+group=option` (experiment)


def recipe_groups(*extra: str) -> str:
    """The ``--help`` lines of the running recipe's config groups (``group: opt1, opt2``).

    Its defaults list (``hydra.runtime.choices``, hydra's own groups left out) plus the groups
    it takes with ``+group=option``; the OmegaConf resolver ``${recipe_groups:}``.
    """
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    choices = HydraConfig.get().runtime.choices
    groups = [g for g in reversed(list(choices)) if not g.startswith("hydra/") and g != "hydra"]
    groups += [g for g in (*_EXTRA_GROUPS, *extra) if g not in groups]
    loader = GlobalHydra.instance().config_loader()
    lines = []
    for group in groups:
        options = ", ".join(sorted(loader.get_group_options(group)))
        prefix = "+" if group not in choices else ""
        now = choices.get(group) or "null"
        lines.append(f"{prefix}{group}: {options}  (now: {now})")
    return "\n".join(lines) + "\n"


if not OmegaConf.has_resolver("recipe_groups"):
    OmegaConf.register_new_resolver("recipe_groups", recipe_groups, use_cache=False)
if not OmegaConf.has_resolver("sweep_subdir"):  # hydra.sweep.subdir of maple.yaml, offline.yaml
    OmegaConf.register_new_resolver("sweep_subdir", sweep_subdir, use_cache=False)


def _sweep_job(config_name: str, cfg: DictConfig) -> dict | None:
    """In a multirun of a sweepable recipe: the job's finished summary (skip), else ``None``
    (``cfg.resume`` set when a checkpoint is there): :mod:`torchrl_maple.cli.sweep_job`."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hydra_cfg = HydraConfig.get()
    if config_name not in SWEEP_RECIPES or hydra_cfg.mode != RunMode.MULTIRUN:
        return None
    return prepare_sweep_job(cfg, hydra_cfg.runtime.output_dir)


def _check_start_up(cfg: DictConfig) -> None:
    """Start-up, before any data: the optional logger package, and the process's allocation
    policy (:func:`~torchrl_maple.allocator.keep_freed_memory`; ``TORCHRL_MAPLE_MALLOC``)."""
    keep_freed_memory()
    logger_type = OmegaConf.select(cfg, "logger.type")
    if logger_type is not None:
        require_logger(str(logger_type))


def _checked(fn: Callable[[DictConfig], object]) -> Callable[[DictConfig], object]:
    """``fn`` after the start-up checks (a bad logger name is a user error like any other)."""

    def run(cfg: DictConfig):
        try:
            _check_start_up(cfg)
        except MissingExtraError as err:
            sys.stderr.write(f"error: {err}\n")
            raise SystemExit(EXIT_USER_ERROR) from None
        return fn(cfg)

    return run


def override_error(err: BaseException) -> str:
    """The one line of hydra's own message for command-line overrides that do not compose (a
    key that is not in the config, an unknown group option, a malformed value): its search
    path left out, the first line of its cause added."""
    text = str(err).split("Config search path")[0]
    if err.__cause__ is not None:
        text += f" ({str(err.__cause__).splitlines()[0]})"
    return " ".join(line.strip() for line in text.splitlines() if line.strip())


_FULL_ERROR = "HYDRA_FULL_ERROR"
"""Set while hydra composes a plain ``key=value`` run, so that its composition errors reach
the recipe's entry (instead of hydra's report and exit status 1); unset once the recipe runs."""
_HOLDING: list[bool] = []
"""Non-empty while :func:`_composition_errors` holds ``HYDRA_FULL_ERROR``."""


@contextlib.contextmanager
def _composition_errors(args: list[str]) -> Iterator[bool]:
    """Around ``hydra.main``: yields whether hydra's own errors raised while it composes the
    config (before the recipe starts) reach the caller. Only plain ``key=value`` command lines
    (any ``-`` flag, such as ``--help``, ``--cfg`` or ``--multirun``, and ``hydra.mode=`` are
    left to hydra), and not when the user set ``HYDRA_FULL_ERROR`` already."""
    from hydra.core.global_hydra import GlobalHydra

    plain = not any(a.startswith(("-", "hydra.mode=")) for a in args)
    if not plain or GlobalHydra.instance().is_initialized() or _FULL_ERROR in os.environ:
        yield False
        return
    os.environ[_FULL_ERROR] = "1"
    _HOLDING.append(True)
    try:
        yield True
    finally:
        _composed()


def _composed() -> None:
    """The config is composed: from here on hydra reports errors its own way."""
    if _HOLDING:
        _HOLDING.clear()
        os.environ.pop(_FULL_ERROR, None)


def _report_as_hydra(err: Exception) -> None:
    """Hydra's own report of an error that is not a composition error (exits)."""
    from hydra._internal.utils import run_and_report

    _composed()

    def again():
        raise err

    run_and_report(again)


def recipe(
    config_name: str, *, config_path: str = "config", extra_groups: tuple[str, ...] = ()
) -> Callable[[Callable[[DictConfig], object]], Callable[[], object]]:
    """Decorate a recipe's ``main(cfg)``: ``hydra.main`` on ``<recipe dir>/<config_path>``."""
    import hydra

    def decorator(fn: Callable[[DictConfig], object]) -> Callable[[], object]:
        config_dir = str((Path(inspect.getfile(fn)).resolve().parent / config_path).resolve())

        @functools.wraps(fn)
        def run(cfg: DictConfig):
            _composed()
            with tqdm_logging(quiet_torchrl=True):
                finished = _sweep_job(config_name, cfg)
                if finished is not None:
                    return finished
                return user_errors(_checked(fn))(cfg)

        _EXTRA_GROUPS[:] = list(extra_groups)
        hydra_main = hydra.main(version_base=None, config_path=config_dir, config_name=config_name)(
            run
        )

        @functools.wraps(hydra_main)
        def entry(cfg_passthrough=None):
            if cfg_passthrough is not None:
                return hydra_main(cfg_passthrough)
            from hydra.errors import HydraException

            with _composition_errors(sys.argv[1:]) as caught:
                try:
                    return hydra_main(cfg_passthrough)
                except Exception as err:  # with ``caught``: raised before the recipe started
                    if not caught:
                        raise
                    if not isinstance(err, HydraException):
                        _report_as_hydra(err)  # exit status 1, as hydra reports it
                    problem = override_error(err)
            fix = f"python {sys.argv[0]} --help lists the groups, --cfg job the keys"
            sys.stderr.write(f"error: {problem}. Fix: {fix}\n")
            raise SystemExit(EXIT_USER_ERROR)

        return entry

    return decorator
