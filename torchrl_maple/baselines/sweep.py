"""The benchmark sweep's plan: datasets, shared world models and runs, as command lines.

``recipes/benchmark.py`` turns ``tasks x algos x seeds`` into three stages and runs the last
two through a hydra launcher (one job per command line, one torch thread each):

1. datasets: ``<dataset_dir>/<family>-<quality>-v5.hdf5`` collected from the shipped behaviour
   snapshots when missing (``recipes/collect.py``'s machinery);
2. world models: one per (task, seed, ensemble setting) -- MAPLE and MOPO-loose share the
   ``maple`` ensemble (m = 20), MAPLE-200 trains ``maple200`` (m = 200, paper Sec. 6.3.2),
   MOPO has its own (m = 7) -- in
   ``<root>/<task>/world_models/<setting>/seed_<S>/world_model.pt``;
3. runs: ``<root>/<task>/<algo>/seed_<S>/summary.json``.

:func:`schedule` launches stages 2 and 3 as two multiruns: the world models together with the
model-free runs (which need no world model, so no core waits while the ensembles train), then
the model-based runs; each costliest first, so that a long job does not start last.

A job whose ``summary.json`` (or ``world_model.pt``) exists is finished and skipped, unless the
summary is marked stopped (NaN or an error) or cannot be read: that job runs again; a job with
a checkpoint (a world model: its training state) is resumed (``resume=true``). A job holds a
lock on ``<directory>/.job.lock`` while it runs, so two sweeps on one root (say, two drivers of
different algos) never run the same job twice: the second skips it as ``busy``.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from torchrl_maple.baselines.losses import BASELINES
from torchrl_maple.data import resolve_gym_id
from torchrl_maple.errors import UnknownNameError
from torchrl_maple.summaries import summary_finished
from torchrl_maple.world_model.resume import training_checkpoint_path

MODEL_BASED = {"maple": "maple", "mopo_loose": "maple", "maple200": "maple200", "mopo": "mopo"}
"""Model-based algo -> its ensemble setting (the ``world_model`` config it trains)."""
ALGOS = (*MODEL_BASED, *BASELINES)
FAMILIES = ("halfcheetah", "hopper", "walker2d", "inverteddoublependulum", "pendulum")
QUALITIES = ("random", "medium", "expert", "medium-replay", "medium-expert")


@dataclass
class Job:
    """One command line of a stage: ``python <argv>``, finished when ``done_file`` exists."""

    name: str
    argv: list[str]
    directory: str
    done_file: str
    resume_file: str | None = None
    meta: dict = field(default_factory=dict)
    threads: int = 1  # torch, OpenMP and MKL threads of the job's process

    def finished(self) -> bool:
        """A world model: its file exists. A run: its ``summary.json`` reads and is not marked
        stopped (a run that stopped on NaN or an error, or a damaged summary, runs again)."""
        if os.path.basename(self.done_file) == "summary.json":
            return summary_finished(self.done_file)
        return os.path.isfile(self.done_file)

    def running_elsewhere(self) -> bool:
        """Whether another process holds this job's lock (it is running now)."""
        return lock_held(self.directory)

    def to_dict(self) -> dict:
        return asdict(self)


def parse_task(task: str) -> tuple[str, str, str]:
    """``"hopper-medium-replay"`` -> ``("hopper", "medium-replay", "Hopper-v5")``."""
    family, _, quality = str(task).partition("-")
    if family not in FAMILIES or quality not in QUALITIES:
        raise UnknownNameError(
            "tasks",
            task,
            f"unknown task: write <family>-<quality> with family in {list(FAMILIES)} and "
            f"quality in {list(QUALITIES)}",
            "tasks=[hopper-medium] (for example)",
        )
    return family, quality, resolve_gym_id(family)


def check_sweep(tasks, algos, seeds) -> None:
    """One clear error for a bad sweep, before anything runs: each of ``tasks``, ``algos`` and
    ``seeds`` a non-empty list without repeats of known tasks, known algos, ints >= 0."""
    from torchrl_maple.settings import int_list, name_list

    name_list("tasks", tasks, example="tasks=[halfcheetah-medium,hopper-medium]")
    for task in tasks:
        parse_task(task)
    name_list("algos", algos, ALGOS)
    int_list("seeds", seeds, minimum=0)


def dataset_path(dataset_dir: str | os.PathLike, task: str) -> Path:
    family, quality, _ = parse_task(task)
    return Path(dataset_dir) / f"{family}-{quality}-v5.hdf5"


RELATIVE_COST = {
    "world_model/maple200": 120,
    "world_model/maple": 30,
    "world_model/mopo": 15,
    "maple200": 400,
    "maple": 100,
    "mopo_loose": 60,
    "cql": 75,
    "mopo": 35,
    "td3bc": 35,
    "iql": 30,
    "bc": 6,
}
"""CPU minutes of one job at ``budget=cpu`` on the 2-core machine of docs/baselines.md (rounded);
only their order matters: :func:`schedule` starts the costliest jobs first."""


def job_cost(job: Job) -> float:
    """:data:`RELATIVE_COST` of a world-model job (by setting) or a run (by algo); 0 if unknown."""
    setting = job.meta.get("setting")
    key = f"world_model/{setting}" if setting else job.meta.get("algo", "")
    return RELATIVE_COST.get(key, 0)


def schedule(world_models: list[Job], runs: list[Job]) -> dict[str, list[Job]]:
    """The two launches: ``world_models`` (the ensembles and every model-free run, which can
    run while the ensembles train) and ``runs`` (the model-based runs, which read them); each
    sorted costliest first (a stable sort: equal costs keep their task and seed order)."""
    free = [j for j in runs if j.meta.get("algo") not in MODEL_BASED]
    based = [j for j in runs if j.meta.get("algo") in MODEL_BASED]

    def order(jobs: list[Job]) -> list[Job]:
        return sorted(jobs, key=job_cost, reverse=True)

    return {"world_models": order([*world_models, *free]), "runs": order(based)}


def world_model_jobs(root, tasks, algos, seeds, dataset_dir, recipes, common) -> list[Job]:
    """One training job per (task, seed, ensemble setting) that the model-based algos need."""
    settings = sorted({MODEL_BASED[a] for a in algos if a in MODEL_BASED})
    jobs = []
    for task in tasks:
        for seed in seeds:
            for setting in settings:
                d = Path(root) / task / "world_models" / setting / f"seed_{seed}"
                argv = [
                    str(Path(recipes) / "train_world_model.py"),
                    f"dataset.path={dataset_path(dataset_dir, task)}",
                    f"world_model={setting}",
                    f"seed={seed}",
                    f"hydra.run.dir={d}",
                    *common(setting),
                ]
                jobs.append(
                    Job(
                        f"{task}/world_model/{setting}/seed_{seed}",
                        argv,
                        str(d),
                        str(d / "world_model.pt"),
                        str(training_checkpoint_path(d)),
                        meta={"task": task, "seed": seed, "setting": setting},
                    )
                )
    return jobs


def run_jobs(root, tasks, algos, seeds, dataset_dir, recipes, common) -> list[Job]:
    """One job per (task, algo, seed): ``recipes/maple.py`` (with the shared world model) or
    ``recipes/offline.py``; ``resume=true`` where a checkpoint exists."""
    jobs = []
    for task in tasks:
        for algo in algos:
            for seed in seeds:
                d = Path(root) / task / algo / f"seed_{seed}"
                data = f"dataset.path={dataset_path(dataset_dir, task)}"
                if algo in MODEL_BASED:
                    wm = Path(root) / task / "world_models" / MODEL_BASED[algo] / f"seed_{seed}"
                    script, extra = "maple.py", [f"world_model.path={wm / 'world_model.pt'}"]
                    ckpt = d / "checkpoints" / "checkpoint.pt"
                else:
                    script, extra, ckpt = "offline.py", [], d / "checkpoints" / "checkpoint.pt"
                argv = [
                    str(Path(recipes) / script),
                    f"algo={algo}",
                    data,
                    f"seed={seed}",
                    *extra,
                    f"hydra.run.dir={d}",
                    *common(algo),
                ]
                jobs.append(
                    Job(
                        f"{task}/{algo}/seed_{seed}",
                        argv,
                        str(d),
                        str(d / "summary.json"),
                        str(ckpt),
                        meta={"task": task, "algo": algo, "seed": seed},
                    )
                )
    return jobs


LOCK_FILE = ".job.lock"


def _try_flock(f, fcntl, attempts: int) -> bool:
    """``LOCK_EX | LOCK_NB`` on ``f``, up to ``attempts`` tries 0.1 s apart."""
    for i in range(attempts):
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if i + 1 < attempts:
                time.sleep(0.1)
    return False


@contextlib.contextmanager
def job_lock(job: Job, attempts: int = 20):
    """Hold ``<directory>/.job.lock`` (``fcntl.flock``, released when the process ends, even
    when it is killed); yields whether it was taken (False: another process holds it).

    It retries for ``attempts x 0.1 s``: a :func:`lock_held` probe (a status view, another
    sweep's planning) holds the lock for microseconds, a running job for its whole run.
    """
    try:
        import fcntl
    except ImportError:  # no POSIX locks (Windows): no protection against a second sweep
        yield True
        return
    os.makedirs(job.directory, exist_ok=True)
    with open(os.path.join(job.directory, LOCK_FILE), "a") as f:
        if not _try_flock(f, fcntl, attempts):
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def lock_held(directory: str | os.PathLike) -> bool:
    """Whether a process holds ``directory``'s job lock now; creates nothing (no lock file:
    nobody has run the job with a lock)."""
    path = os.path.join(directory, LOCK_FILE)
    if not os.path.isfile(path):
        return False
    try:
        import fcntl
    except ImportError:
        return False
    with open(path, "a") as f:
        if not _try_flock(f, fcntl, 1):
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
        return False


def execute(job: Job) -> dict:
    """Run ``job`` in a subprocess with ``job.threads`` OpenMP/MKL threads (default 1; the
    recipe's own ``threads=`` sets torch's; log: ``<directory>/job.log``).

    Returns ``{"name", "status": "skipped" | "busy" | "done" | "failed", "returncode", "log"}``
    (``busy``: another sweep runs it now); never raises for a failed run, so that one bad run
    does not stop the launcher's other jobs.
    """
    if job.finished():
        return {"name": job.name, "status": "skipped", "returncode": 0, "log": None}
    log = os.path.join(job.directory, "job.log")
    with job_lock(job) as held:
        if not held:
            return {"name": job.name, "status": "busy", "returncode": 0, "log": log}
        if job.finished():  # finished by the sweep that held the lock a moment ago
            return {"name": job.name, "status": "skipped", "returncode": 0, "log": None}
        argv = list(job.argv)
        if job.resume_file and os.path.isfile(job.resume_file):
            argv.append("resume=true")
        threads = str(int(job.threads))
        env = {**os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
        with open(log, "a") as f:
            proc = subprocess.run(
                [sys.executable, *argv], stdout=f, stderr=subprocess.STDOUT, env=env
            )
    ok = proc.returncode == 0 and job.finished()
    return {
        "name": job.name,
        "status": "done" if ok else "failed",
        "returncode": proc.returncode,
        "log": log,
    }
