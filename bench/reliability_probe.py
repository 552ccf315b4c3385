"""Hostile-input probe of the results, ranges, resume and protocol surfaces.

    python bench/reliability_probe.py [--no-recipes]

Runs hand-written hostile cases (other inputs than the examples in the tests) through the
library and the command lines, per class, and prints, per class and in total, how many were a
``clear_error`` (the package's own error naming the thing, or one ``error:`` line and exit
status 2), ``fine`` (accepted and handled as promised: a malformed file skipped with a warning,
a stopped run listed apart), ``traceback`` (any other exception, or a traceback on stderr) or
``silently_wrong`` (accepted, with a wrong result). ``--no-recipes`` skips the recipe cases
(each starts a Python process and trains a BC smoke run for a few seconds).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import subprocess
import sys
import tempfile
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTCOMES = ("clear_error", "fine", "traceback", "silently_wrong")
results: dict[str, Counter] = defaultdict(Counter)
log = logging.getLogger("probe")


def lib(cls: str, name: str, fn, named: str | None = None, fine=None) -> None:
    """``fn()``: a MapleError naming ``named`` is clear; a return is fine if ``fine(value)``."""
    from torchrl_maple.errors import MapleError

    try:
        value = fn()
    except MapleError as err:
        outcome = "clear_error" if named is None or named in str(err) else "silently_wrong"
    except Exception as err:  # noqa: BLE001 - what the probe counts
        outcome = "traceback"
        log.warning("%s/%s: %s: %s", cls, name, type(err).__name__, err)
    else:
        outcome = "fine" if fine is not None and fine(value) else "silently_wrong"
    results[cls][outcome] += 1
    if outcome in ("traceback", "silently_wrong"):
        log.warning("%s/%s: %s", cls, name, outcome)


def cli(cls: str, name: str, argv: list[str], named: str | None = None, fine=None) -> None:
    """A command line: one ``error:`` line, exit 2 is clear; exit 0 is fine if ``fine()``."""
    proc = subprocess.run(
        [sys.executable, *argv], capture_output=True, text=True, cwd=ROOT, timeout=600
    )
    err = proc.stderr
    if "Traceback" in err:
        outcome = "traceback"
    elif proc.returncode == 2 and sum("error:" in x for x in err.splitlines()) == 1:
        outcome = "clear_error" if named is None or named in err else "silently_wrong"
    elif proc.returncode == 0 and fine is not None and fine():
        outcome = "fine"
    else:
        outcome = "silently_wrong"
    results[cls][outcome] += 1
    if outcome in ("traceback", "silently_wrong"):
        log.warning("%s/%s: %s (exit %s) %s", cls, name, outcome, proc.returncode, err[-300:])


def _summary(root: Path, n: int, folder: str | None = None, **fields) -> Path:
    """``root/walker2d-medium/iql/seed_<n>/summary.json`` (``fields`` override, ``raw``: text)."""
    d = root / "walker2d-medium" / "iql" / (folder or f"seed_{n}")
    d.mkdir(parents=True, exist_ok=True)
    data = {"task": "walker2d-medium", "algo": "iql", "seed": n, "budget": "cpu", **fields}
    (d / "summary.json").write_text(fields["raw"] if "raw" in fields else json.dumps(data))
    return d / "summary.json"


def _n_seeds(out: Path) -> str | None:
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    return rows[0]["n_seeds"] if rows else None


def ranges(tmp: Path) -> None:
    from torchrl_maple.baselines.budget import check_count
    from torchrl_maple.configs import MapleTrainerConfig, WorldModelTrainingConfig
    from torchrl_maple.configs.run import check_seed
    from torchrl_maple.envs.perturb import parse_perturbation, register_perturbed_env
    from torchrl_maple.report import write_report

    c = "ranges"
    lib(c, "trainer batch 2**20", lambda: MapleTrainerConfig(batch_size=2**20), "65536")
    lib(c, "rollout batch 1e8", lambda: MapleTrainerConfig(rollout_batch_size=10**8))
    lib(c, "members 5000", lambda: WorldModelTrainingConfig(num_members=5000), "1000")
    lib(c, "budget episodes 5e3", lambda: check_count("budget.eval_episodes", 5e3), "1000")
    lib(c, "budget batch 2.5", lambda: check_count("budget.algos.x.batch_size", 2.5))
    for spec in ("friction:250", "mass:0.001", "gravity:nan", "gravity:-0", "mass:1e400"):
        lib(c, spec, lambda s=spec: parse_perturbation(s), "perturbation")
    lib(c, "seed -1", lambda: check_seed("seed", -1), "seed=-1")
    lib(c, "seed 2**40", lambda: check_seed("seed", 2**40), "seed=")
    lib(c, "seed True", lambda: check_seed("seed", True), "seed=True")
    pair = ("friction:1.5", "friction:1.5000000001")
    lib(
        c,
        "exact ids",
        lambda: [register_perturbed_env("Hopper-v5", p) for p in pair],
        fine=lambda ids: ids[0] != ids[1],
    )
    root = tmp / "ranges"
    _summary(root, 0, last_normalized_score=1.0)
    for reps in (10**7, True, 2.5):
        lib(c, f"reps {reps}", lambda r=reps: write_report(root, tmp / "r", reps=r), "reps=")
    cli(c, "cli reps -1", ["-m", "torchrl_maple.report", str(root), "--reps", "-1"], "reps=-1")


def reader(tmp: Path) -> None:
    from torchrl_maple.report import write_report

    c = "reader"
    bad = {
        "seed 3.7": dict(seed=3.7),
        "seed list": dict(seed=[1]),
        "curve dict": dict(curve={"a": 1}),
        "curve null score text": dict(curve=[{"updates": "x", "normalized_score": 1}]),
        "score text": dict(last_normalized_score="high"),
        "json number": dict(raw="42"),
        "empty file": dict(raw=""),
        "task empty": dict(task=""),
        "status weird": dict(status="paused"),
        "protocol list": dict(protocol=[1]),
    }
    for i, (name, fields) in enumerate(bad.items()):
        root = tmp / f"reader{i}"
        _summary(root, 0, last_normalized_score=10.0)
        _summary(root, 9, **{"last_normalized_score": 5.0, **fields})
        lib(
            c,
            name,
            lambda r=root, i=i: write_report(r, tmp / f"out{i}", reps=10),
            fine=lambda _, i=i: _n_seeds(tmp / f"out{i}") == "1",
        )
        lib(
            c,
            name + " strict",
            lambda r=root: write_report(r, tmp / "s", reps=10, strict=True),
            "seed_9/summary.json",
        )
    root = tmp / "folders"
    _summary(root, 0, last_normalized_score=1.0)
    _summary(root, 1, folder="seed_x1", last_normalized_score=1.0)
    logs = root / "walker2d-medium" / "cql" / "seed_0" / "logs" / "a" / "scalars" / "eval"
    logs.mkdir(parents=True)
    (logs / "normalized_score.csv").write_text("abc,def\n")
    status = ["-m", "torchrl_maple.summaries", "status", str(root)]
    cli(c, "status seed_x1 + csv", status, fine=lambda: True)
    cli(c, "status strict", [*status, "--strict"], "seed_x1")  # the first found
    target = tmp / "a_file"
    target.write_text("x")
    report = ["-m", "torchrl_maple.report", str(root), "--reps", "10", "--out", str(target)]
    cli(c, "report out file", report, "existing file")
    cli(c, "report overwrite", [*report, "--overwrite"], fine=lambda: target.is_dir())
    cli(c, "report missing root", ["-m", "torchrl_maple.report", str(tmp / "nope")], "nope")


def stopped_and_protocols(tmp: Path) -> None:
    from torchrl_maple.deploy.table5 import merge_rows
    from torchrl_maple.report import write_report
    from torchrl_maple.summaries import summary_finished

    c = "stopped"
    root = tmp / "stopped"
    _summary(root, 0, last_normalized_score=10.0)
    s = _summary(root, 1, last_normalized_score=99.0, status="stopped", reason="NaN at 5")
    lib(
        c,
        "report",
        lambda: write_report(root, tmp / "so", reps=10),
        fine=lambda f: _n_seeds(tmp / "so") == "1" and "NaN at 5" in f["results.md"].read_text(),
    )
    lib(c, "sweep", lambda: summary_finished(s), fine=lambda done: not done)
    s.write_text(json.dumps({"task": "walker2d-medium", "algo": "iql", "stopped": "inf"}))
    lib(c, "old partial", lambda: summary_finished(s), fine=lambda done: not done)
    only = tmp / "only_stopped"
    _summary(only, 0, status="stopped", reason="err")
    lib(c, "only stopped", lambda: write_report(only, tmp / "o", reps=10), "1 stopped")

    c = "protocols"
    proto = dict(seed=10_000, episodes=10, max_steps=None, deterministic=True)
    for key, other in (("episodes", 3), ("max_steps", 50), ("deterministic", False)):
        root = tmp / f"p_{key}"
        _summary(root, 0, last_normalized_score=1.0, protocol=proto)
        _summary(root, 1, last_normalized_score=2.0, protocol={**proto, key: other})
        lib(c, key, lambda r=root: write_report(r, tmp / "po", reps=10), key)
    root = tmp / "p_budget"
    _summary(root, 0, last_normalized_score=1.0)
    _summary(root, 1, last_normalized_score=2.0, budget="paper")
    lib(c, "budget", lambda: write_report(root, tmp / "pb", reps=10), "budget")
    lib(
        c,
        "twice",
        lambda: write_report([root, root], tmp / "pt", reps=10, mix_protocols=True),
        fine=lambda _: _n_seeds(tmp / "pt") == "2",
    )
    row = dict(
        run_dir="/a",
        algo="cql",
        label="CQL",
        dataset="d",
        epoch=1,
        family="hopper",
        field=None,
        factor=None,
        normalized_score=1.0,
        episodes=10,
        protocol={**proto, "seed": 0, "budget": "cpu"},
    )
    new = {**row, "run_dir": "/b", "protocol": {**row["protocol"], "deterministic": False}}
    lib(c, "table5 merge", lambda: merge_rows([row], [new]), "deterministic")
    lib(
        c,
        "table5 same run",
        lambda: merge_rows([row], [{**row, "normalized_score": 2.0}]),
        fine=lambda rows: [r["normalized_score"] for r in rows] == [2.0],
    )


def recipes(tmp: Path) -> None:
    c = "resume+override"
    run = tmp / "bc"
    base = ["recipes/offline.py", "algo=bc", "budget=smoke", "budget.updates=20", "progress=false"]
    proc = subprocess.run(
        [
            sys.executable,
            *base,
            "dataset=smoke",
            "dataset.generate_size=300",
            f"hydra.run.dir={run}",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    if proc.returncode:
        log.warning("the BC smoke run failed: %s", proc.stderr[-500:])
        return
    data = next(run.glob("*.hdf5"))
    same = [
        f"dataset.path={data}",
        "dataset.generate_env=HalfCheetah-v5",
        "dataset.generate_size=300",
        f"hydra.run.dir={run}",
        "resume=true",
    ]
    cli(c, "resume batch", [*base, *same, "budget.algos.default.batch_size=32"], "batch_size")
    cli(
        c,
        "resume eval steps",
        [*base, *same, "budget.algos.default.eval_max_steps=50"],
        "eval_max_steps",
    )
    cli(
        c,
        "resume empty",
        [*base, f"dataset.path={data}", f"hydra.run.dir={tmp / 'e'}", "resume=true"],
        "nothing to resume",
    )
    cli(
        c,
        "dataset env ant",
        [*base, f"dataset.path={data}", "dataset.env_id=Ant-v5", f"hydra.run.dir={tmp / 'ant'}"],
        "Ant-v5",
    )
    cli(
        c,
        "batch 10**8",
        [
            *base,
            f"dataset.path={tmp / 'none.hdf5'}",
            "batch_size=100000000",
            f"hydra.run.dir={tmp / 'b'}",
        ],
        "batch_size=100000000",
    )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-recipes", action="store_true", help="skip the recipe cases")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(message)s")
    log.setLevel(logging.WARNING)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        ranges(tmp)
        reader(tmp)
        stopped_and_protocols(tmp)
        if not args.no_recipes:
            recipes(tmp)
    total = Counter()
    for cls, counts in results.items():
        total.update(counts)
        print(f"{cls:<16} " + ", ".join(f"{k} {counts[k]}" for k in OUTCOMES))
    print(f"{'total':<16} " + ", ".join(f"{k} {total[k]}" for k in OUTCOMES))
    return {cls: dict(c) for cls, c in results.items()}


if __name__ == "__main__":
    main()
