"""The ``task`` config group: one file per dataset, chosen by ``task=`` or the dataset's metadata.

``recipes/config/task/<family>-<quality>.yaml`` holds the env id, the quality and each
algorithm's per-task rollout length ``H`` and penalty coefficient ``lambda``: MAPLE's (paper
App. B.3: H = 10, lambda = 0.25 except lambda = 5.0 on HalfCheetah medium-expert and H = 5,
lambda = 1.0 on Hopper mixed = medium-replay), MAPLE-200's (App. F) and MOPO's (its official
D4RL configs). The algo configs read them with ``${oc.select:task.<algo>.horizon,<default>}``,
so ``--cfg job --resolve`` shows the values of an explicit ``task=``.

Without ``task=``, :func:`with_task` picks the file from the dataset: env id (metadata, or
the recipe's ``env_id``) and quality (the metadata's ``quality``, else its ``behavior_policy``,
else a D4RL-style file name such as ``hopper-medium-replay-v2.hdf5``). A dataset whose task is
not known (a file named ``data.hdf5``, another env) runs with the algo's defaults after one
warning.
"""

from __future__ import annotations

import contextlib
import copy
import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from torchrl_maple.data import OfflineDataset, env_family
from torchrl_maple.data.quality import QUALITIES, dataset_quality, task_name
from torchrl_maple.errors import ConfigError

__all__ = [
    "QUALITIES",
    "dataset_quality",
    "task_name",
    "task_env_id",
    "with_task",
]
log = logging.getLogger(__name__)


def task_env_id(cfg: DictConfig) -> str | None:
    """The env id of the chosen task, if any."""
    return OmegaConf.select(cfg, "task.env_id", default=None)


CONFIG_DIR = Path(__file__).resolve().parents[2] / "recipes" / "config"
"""The recipes' config folder of a source checkout (used outside a hydra context)."""


@contextlib.contextmanager
def _hydra_context():
    """The running recipe's hydra, else ``CONFIG_DIR`` through ``initialize_config_dir``."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        yield GlobalHydra.instance().config_loader()
        return
    if not CONFIG_DIR.is_dir():
        raise FileNotFoundError(f"no hydra context and no config folder {CONFIG_DIR}: pass task=")
    with initialize_config_dir(str(CONFIG_DIR), version_base=None):
        yield GlobalHydra.instance().config_loader()


def _load_task(name: str) -> DictConfig | None:
    """``task/<name>.yaml`` of the config search path (``None`` if there is none)."""
    from hydra import compose

    with _hydra_context() as loader:
        if name not in loader.get_group_options("task"):
            return None
        return compose(config_name=f"task/{name}").task


def with_task(
    cfg: DictConfig, dataset: OfflineDataset, env_id: str | None
) -> tuple[str | None, DictConfig]:
    """``(task name, the run's config)``: ``cfg`` itself when ``task=`` was given or no task
    is known, else a copy of it with the dataset's task (``cfg`` is never changed, so the algo's
    H and lambda, ``${oc.select:task.<algo>.horizon,...}``, resolve once, in the copy).

    An explicit ``task=`` must match the dataset's env family (a clear error otherwise). The
    group is read from the running recipe's config search path, else from :data:`CONFIG_DIR`.
    """
    name, task = _find_task(cfg, dataset, env_id)
    if task is None:
        return name, cfg
    run = copy.deepcopy(cfg)  # its own nodes: the algo's interpolations read the copy's task
    with open_dict(run):
        run.task = task
    return name, run


def _find_task(
    cfg: DictConfig, dataset: OfflineDataset, env_id: str | None
) -> tuple[str | None, DictConfig | None]:
    """The task's name and, where it comes from the dataset, its config node."""
    if OmegaConf.select(cfg, "task") is not None:
        task_env = task_env_id(cfg)
        if env_id and task_env and env_family(task_env) != env_family(env_id):
            raise ConfigError(
                "task",
                str(cfg.task.name),
                f"a {task_env} task but the dataset {dataset.path} is {env_id} data",
                f"pass task={task_name(env_id, 'medium')} (or another quality), or leave task "
                "unset to choose it from the dataset",
            )
        return str(cfg.task.name), None
    name = task_name(env_id, dataset_quality(dataset))
    task = None if name is None else _load_task(name)
    if task is None:
        why = "its quality is unknown" if env_id else "its env id is unknown"
        algo = OmegaConf.select(cfg, "algo.name", default="the algo")
        log.warning(
            "dataset %s: no task config (%s; known: <env>-{%s}); %s runs with its default "
            "H and lambda. Pass task=<name> to choose one.",
            dataset.path,
            why if name is None else f"no task/{name}.yaml",
            ",".join(QUALITIES),
            algo,
        )
        return None, None
    log.info("task %s (from the dataset's metadata)", name)
    return name, task
