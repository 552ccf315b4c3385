"""The benchmark sweep: tasks x algos x seeds on one budget, through a hydra launcher.

    python recipes/benchmark.py tasks=[halfcheetah-medium,hopper-medium,walker2d-medium] \
        algos=[maple,mopo,iql,cql,td3bc,bc] seeds=[0,1,2] budget=cpu root=DIR
    python recipes/benchmark.py ... hydra/launcher=submitit_slurm hydra.launcher.partition=P

Collects the missing datasets (``recipes/collect.py``'s machinery, 200,000 transitions at
budget=cpu), trains one world model per (task, seed, ensemble setting), runs every algorithm
(``recipes/maple.py`` / ``recipes/offline.py``) as launcher jobs with ``threads`` torch threads
each (default 1), and writes ``DIR/<task>/<algo>/seed_<S>/summary.json`` and the report
``DIR/report``. Two launches (``sweep.schedule``): the world models with the model-free runs,
then the model-based runs, costliest first in each. A rerun skips finished runs and resumes
killed ones from their checkpoints. ``python -m torchrl_maple.baselines.status DIR`` shows where
a sweep stands (the driver prints it at its end too).
"""

from __future__ import annotations

import hashlib
import json
import logging
import subprocess
import sys
import time
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from torchrl_maple.baselines import resolve_budget
from torchrl_maple.baselines.status import format_status, sweep_status
from torchrl_maple.baselines.sweep import (
    Job,
    dataset_path,
    execute,
    parse_task,
    run_jobs,
    schedule,
    world_model_jobs,
)
from torchrl_maple.cli import check_benchmark, recipe
from torchrl_maple.errors import ConfigError, ResultsError
from torchrl_maple.io import atomic_write_json

log = logging.getLogger(__name__)

RECIPES = Path(__file__).resolve().parent


def collect_missing(cfg: DictConfig, dataset_dir: Path, size: int) -> list[str]:
    """Collect each task's dataset from the shipped snapshots unless the file exists."""
    from torchrl_maple.behavior.datasets import collect_quality

    made = []
    missing = [t for t in cfg.tasks if not dataset_path(dataset_dir, t).exists()]
    for task in tqdm(missing, desc="datasets", unit="dataset", disable=not missing):
        _, quality, env_id = parse_task(task)
        path = dataset_path(dataset_dir, task)
        collect_quality(
            env_id, quality, size, seed=int(cfg.dataset_seed), path=path, progress=False
        )
        made.append(str(path))
    return made


def _forwarded(hydra_cfg) -> tuple[list[str], list[str]]:
    """(budget overrides for every job, launcher overrides for the stage's multirun)."""
    task = list(hydra_cfg.overrides.task)
    budget = [f"budget={hydra_cfg.runtime.choices['budget']}"]
    budget += [o for o in task if o.lstrip("+~").startswith("budget.")]
    launcher = [
        o for o in hydra_cfg.overrides.hydra if o.startswith(("hydra/launcher=", "hydra.launcher."))
    ]
    return budget, launcher


def launch(stage: str, jobs: list[Job], cfg: DictConfig, launcher: list[str]) -> None:
    """Run the unfinished ``jobs`` as one hydra multirun (``stage=job``) on the launcher."""
    todo = [j for j in jobs if not j.finished() and not j.running_elsewhere()]
    if not todo:
        return
    root = Path(cfg.root)
    # one plan file per job list: two sweeps on one root never read each other's plan
    digest = hashlib.sha1("\n".join(j.name for j in todo).encode()).hexdigest()[:10]
    stage = f"{stage}-{digest}"
    plan = root / ".benchmark" / f"{stage}.json"
    atomic_write_json([j.to_dict() for j in todo], plan)
    choice = HydraConfig.get().runtime.choices["hydra/launcher"]
    extra = [f"hydra.launcher.n_jobs={int(cfg.n_jobs)}"] if choice == "joblib" else []
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--multirun",
        "stage=job",
        f"plan={plan}",
        "job=" + ",".join(str(i) for i in range(len(todo))),
        f"root={root}",
        f"hydra.sweep.dir={root / '.benchmark' / stage}",
        *launcher,
        *extra,
    ]
    subprocess.run(cmd, check=False)


def run_one(cfg: DictConfig) -> dict:
    jobs = json.loads(Path(cfg.plan).read_text())
    return execute(Job(**jobs[int(cfg.job)]))


def plan_and_run(cfg: DictConfig) -> dict:
    check_benchmark(cfg)  # tasks, algos, seeds (non-empty, no repeats), n_jobs, sizes
    budget = OmegaConf.to_container(cfg.budget, resolve=True)
    for algo in cfg.algos:
        resolve_budget(budget, algo)  # a clear error for a bad budget before any work
    root = Path(cfg.root).resolve()
    t0 = time.perf_counter()
    dataset_dir = Path(cfg.dataset_dir) if cfg.dataset_dir else root / "datasets"
    size = int(cfg.dataset_size or budget.get("dataset_size") or 200_000)
    collected = collect_missing(cfg, dataset_dir, size)
    budget_args, launcher = _forwarded(HydraConfig.get())
    threads = f"threads={int(cfg.threads)}"

    def wm_args(setting: str) -> list[str]:
        wm = resolve_budget(budget, setting)["world_model"]
        return [f"world_model.{k}={v}" for k, v in wm.items()] + ["progress=false", threads]

    def run_args(algo: str) -> list[str]:
        return [*budget_args, "progress=false", threads]

    common = (
        root,
        list(cfg.tasks),
        list(cfg.algos),
        [int(s) for s in cfg.seeds],
        dataset_dir,
        RECIPES,
    )
    runs = run_jobs(*common, run_args)
    stages = schedule(world_model_jobs(*common, wm_args), runs)
    for job in (j for js in stages.values() for j in js):
        job.threads = int(cfg.threads)
    for stage, jobs in stages.items():
        launch(stage, jobs, cfg, launcher)
    jobs = [j for js in stages.values() for j in js]
    print(format_status(sweep_status(root)))  # every job of the root, this sweep's and others'
    busy = [j for j in jobs if not j.finished() and j.running_elsewhere()]
    failed = [j for j in jobs if not j.finished() and j not in busy]
    summary = {
        "datasets_collected": collected,
        "jobs": len(jobs),
        "busy": [j.name for j in busy],
        "failed": [{"name": j.name, "log": str(Path(j.directory) / "job.log")} for j in failed],
        "seconds": time.perf_counter() - t0,
        "budget": budget.get("name"),
    }
    if cfg.report and any(j.finished() for j in runs):
        from torchrl_maple.report import write_report

        try:
            report = write_report(root, root / "report")
            summary["report"] = {k: str(v) for k, v in report.items()}
        except ResultsError as err:  # a damaged summary.json: the sweep's record is kept
            summary["report_error"] = str(err)
            log.warning("no report: %s", err)
    atomic_write_json(summary, root / "benchmark.json")
    if failed:
        raise RuntimeError(
            f"{len(failed)} of {len(jobs)} jobs failed, e.g. {failed[0].name}: "
            f"see {Path(failed[0].directory) / 'job.log'}; rerun to resume them"
        )
    return summary


@recipe("benchmark")
def main(cfg: DictConfig) -> dict:
    if cfg.stage == "job":
        return run_one(cfg)
    if cfg.stage != "plan":
        raise ConfigError("stage", cfg.stage, "is internal (plan or job)", "leave stage out")
    return plan_and_run(cfg)


if __name__ == "__main__":
    main()
