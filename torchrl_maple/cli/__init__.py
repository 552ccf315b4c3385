"""The recipe layer: hydra configs in, ``torchrl_maple`` objects out.

The only part of the package that imports hydra / omegaconf (the library below never does).
``recipes/*.py`` are thin ``main`` functions decorated with :func:`recipe`; they share the
factories here instead of importing each other through ``sys.path``.
"""

from torchrl_maple.cli.app import recipe, recipe_groups
from torchrl_maple.cli.budgets import check_budget_run
from torchrl_maple.cli.errors import user_errors
from torchrl_maple.cli.factories import (
    make_dataset,
    make_trainer,
    make_world_model,
    resolve_env_id,
)
from torchrl_maple.cli.loggers import MissingExtraError, make_logger, require_logger
from torchrl_maple.cli.tasks import dataset_quality, task_name, with_task

__all__ = [
    "recipe",
    "recipe_groups",
    "check_budget_run",
    "user_errors",
    "make_dataset",
    "make_trainer",
    "make_world_model",
    "resolve_env_id",
    "MissingExtraError",
    "make_logger",
    "require_logger",
    "dataset_quality",
    "task_name",
    "with_task",
]
