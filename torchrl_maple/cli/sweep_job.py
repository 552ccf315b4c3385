"""A recipe run as one job of hydra's own multirun: it skips itself when finished and resumes
itself when killed, so rerunning the same sweep command is the resume.

    python recipes/maple.py -m task=hopper-medium,walker2d-medium algo=maple,mopo seed=0,1,2 \
        'dataset.path=DATA/${task.name}.hdf5' budget=cpu hydra.sweep.dir=ROOT
    python recipes/offline.py -m task=hopper-medium algo=iql,cql,td3bc,bc seed=0,1,2 \
        'dataset.path=DATA/${task.name}.hdf5' hydra.sweep.dir=ROOT

Each job writes into ``ROOT/<task>/<algo>/seed_<seed>/`` (``hydra.sweep.subdir``, from
:func:`sweep_subdir`; without a task the dataset file's stem stands for it). On the joblib launcher
(the recipes' default) the jobs run side by side, one process each; ``hydra/launcher=
submitit_slurm`` or ``ray`` sends them to a cluster instead. What a job does on start:

* ``summary.json`` is there, complete (``status: finished``, written by the recipe once the
  run ended) and of this run (the same algo and seed): the job returns it and does no work;
* a checkpoint is there (``checkpoints/*.pt``, or the run's own ``world_model.pt``): the job
  resumes from it (``resume=true``; the recipe's strict resume checks then refuse a checkpoint
  written with other settings, naming them);
* else it starts from the beginning. A summary marked ``stopped`` (NaN, an error) is not
  finished: the job runs again from its last checkpoint.

A plain run (``hydra.run.dir=DIR``, no ``-m``) never overwrites another run's training state:
into a folder that holds one it starts only with ``resume=true``
(:func:`torchrl_maple.checkpoint.check_run_folder`, which the recipes call with the files they
would write), so a restarted command cannot silently throw hours away.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, open_dict

from torchrl_maple.checkpoint import LATEST
from torchrl_maple.errors import ResultsError
from torchrl_maple.summaries import read_json_object, recipe_finished
from torchrl_maple.world_model.resume import FILENAME as TRAINING_CHECKPOINT

__all__ = [
    "SWEEP_RECIPES",
    "finished_summary",
    "prepare_sweep_job",
    "sweep_subdir",
]

SWEEP_RECIPES = ("maple", "offline")
"""The recipes whose multirun jobs skip when finished and resume when killed."""
_CHECKPOINTS = (f"checkpoints/{LATEST}", f"checkpoints/{TRAINING_CHECKPOINT}", "world_model.pt")
"""A trainer's latest checkpoint, a world model's training state, a trained world model."""
log = logging.getLogger(__name__)


def sweep_subdir(task: str | None, dataset_path: str | None, algo: str, seed: object) -> str:
    """``<task>/<algo>/seed_<seed>``: a job's folder under ``hydra.sweep.dir``.

    Without a task (it then comes from the dataset's metadata) the dataset file's stem names
    the folder, so two datasets of one sweep never share a run directory.

    Examples:
        >>> sweep_subdir("hopper-medium", None, "maple", 2)
        'hopper-medium/maple/seed_2'
        >>> sweep_subdir(None, "data/walker2d-medium-v5.hdf5", "iql", 0)
        'walker2d-medium-v5/iql/seed_0'
    """
    if task in (None, "", "None", "null"):
        task = Path(str(dataset_path)).stem if dataset_path not in (None, "None", "null") else "run"
    return f"{task}/{algo}/seed_{seed}"


def finished_summary(run_dir: str | Path, *, algo: str, seed: int) -> dict | None:
    """The run's ``summary.json`` when it is complete and of this ``algo`` and ``seed``, else
    ``None`` (missing, unreadable, written by the trainer before the recipe finished it, or
    marked ``stopped``)."""
    path = Path(run_dir) / "summary.json"
    if not path.is_file():
        return None
    try:
        summary = read_json_object(path)  # the package's one reader of summaries
    except ResultsError as err:
        log.warning("%s; running this job again", err)
        return None
    if not recipe_finished(summary):
        return None
    if summary.get("algo") != algo or summary.get("seed") != seed:
        log.warning(
            "%s holds the summary of %s seed %s, not %s seed %s: running this job anyway",
            path, summary.get("algo"), summary.get("seed"), algo, seed,
        )  # fmt: skip
        return None
    return summary


def has_checkpoint(run_dir: str | Path) -> bool:
    """Whether a killed job left something to resume from in ``run_dir`` (:data:`_CHECKPOINTS`)."""
    return any((Path(run_dir) / name).is_file() for name in _CHECKPOINTS)


def prepare_sweep_job(cfg: DictConfig, run_dir: str | Path) -> dict | None:
    """Before a multirun job of a :data:`SWEEP_RECIPES` recipe: its finished summary (the job
    then returns it and does nothing), else ``None`` after setting ``cfg.resume`` when a
    checkpoint is there to resume from."""
    algo = str(cfg.algo.name)
    finished = finished_summary(run_dir, algo=algo, seed=int(cfg.seed))
    if finished is not None:
        log.info("%s: finished (summary.json), skipped", run_dir)
        return finished
    if not cfg.get("resume") and has_checkpoint(run_dir):
        log.info("%s: resuming from its checkpoints", run_dir)
        with open_dict(cfg):
            cfg.resume = True
    return None
