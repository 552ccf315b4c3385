"""Where a benchmark sweep stands: one line per job directory under its root.

    python -m torchrl_maple.baselines.status DIR

A sweep at ``budget=cpu`` runs for a day; this reads what its jobs leave on disk, without
touching them, and prints for every ``DIR/<task>/<algo>/seed_<S>`` (and every world model):

* ``state``: ``finished`` (``summary.json`` / ``world_model.pt``), ``running`` (another process
  holds its ``.job.lock``: :func:`~torchrl_maple.baselines.sweep.lock_held`), ``stopped`` (a
  checkpoint, nobody running it: the next sweep resumes it), ``started`` (a log, no
  checkpoint yet: the next sweep starts it again) or ``failed`` (its ``job.log`` ends in a
  traceback);
* the last evaluation logged by the CSV logger (its epoch and normalized score) or, once
  finished, the summary's last and best normalized score, updates and seconds.

A sweep's root lives outside the repository and can be lost with its machine;
``--keep OUT`` copies every finished run's ``summary.json`` to
``OUT/<task>/<algo>/seed_<S>/summary.json`` (atomically, only where it is new or changed), so
the results ledger can be committed and the report rebuilt from it
(``python -m torchrl_maple.report OUT``).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from torchrl_maple.baselines.sweep import lock_held
from torchrl_maple.io import atomic_write_json
from torchrl_maple.trainers.world_model_resume import FILENAME as TRAINING_CHECKPOINT

STATES = ("finished", "running", "stopped", "started", "failed")


def _last_eval(run: Path) -> tuple[int, float] | None:
    """(epoch, normalized score) of the last row of ``logs/*/scalars/eval/normalized_score.csv``."""
    last = None
    for path in sorted(run.glob("logs/*/scalars/eval/normalized_score.csv")):
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if len(r) >= 2]
        if rows:
            last = (int(float(rows[-1][0])), float(rows[-1][1]))
    return last


def _failed(log: Path) -> bool:
    if not log.is_file():
        return False
    with open(log, "rb") as f:
        f.seek(max(0, log.stat().st_size - 4000))
        tail = f.read().decode(errors="replace")
    return "Traceback (most recent call last)" in tail or "\nerror: " in tail


RESUMABLE = ("checkpoint.pt", TRAINING_CHECKPOINT)
"""A run's checkpoint, a world model's training state: a job with one is resumed."""


def job_state(directory: Path, done_file: str) -> str:
    """One of :data:`STATES` for the job that writes ``directory / done_file``."""
    if (directory / done_file).is_file():
        return "finished"
    if lock_held(directory):
        return "running"
    if any((directory / "checkpoints" / name).is_file() for name in RESUMABLE):
        return "stopped"
    return "failed" if _failed(directory / "job.log") else "started"


def sweep_status(root: str | Path) -> list[dict]:
    """Every job directory under ``root`` (runs and world models), in path order."""
    root = Path(root)
    rows = []
    for seed_dir in sorted(root.glob("*/*/seed_*")) + sorted(root.glob("*/world_models/*/seed_*")):
        parts = seed_dir.relative_to(root).parts
        world_model = parts[1] == "world_models"
        algo = f"world_model/{parts[2]}" if world_model else parts[1]
        done = "world_model.pt" if world_model else "summary.json"
        row = {
            "task": parts[0],
            "algo": algo,
            "seed": int(seed_dir.name[len("seed_") :]),
            "state": job_state(seed_dir, done),
            "path": str(seed_dir),
        }
        if row["state"] == "finished" and not world_model:
            s = json.loads((seed_dir / "summary.json").read_text())
            row.update(
                last=s.get("last_normalized_score"),
                best=s.get("best_normalized_score"),
                updates=s.get("updates"),
                seconds=(s.get("seconds") or {}).get("total"),
            )
        elif not world_model:
            last = _last_eval(seed_dir)
            if last is not None:
                row.update(eval_epoch=last[0], last=last[1])
        rows.append(row)
    return rows


def _num(x, fmt: str, width: int = 6) -> str:
    return ("-" if x is None else format(x, fmt)).rjust(width)


def format_status(rows: list[dict]) -> str:
    """A plain-text table of :func:`sweep_status` and a count per state."""
    head = f"{'task':<22} {'algo':<21} {'seed':>4}  {'state':<9} {'last':>6} {'best':>6}  detail"
    lines = [head, "-" * len(head)]
    for r in rows:
        if r["state"] == "finished" and "updates" in r:
            minutes = None if r.get("seconds") is None else r["seconds"] / 60
            detail = f"{r['updates']} updates, {_num(minutes, '.0f', 0)} min"
        elif "eval_epoch" in r:
            detail = f"last evaluation at epoch {r['eval_epoch']}"
        else:
            detail = ""
        lines.append(
            f"{r['task']:<22} {r['algo']:<21} {r['seed']:>4}  {r['state']:<9} "
            f"{_num(r.get('last'), '.1f')} {_num(r.get('best'), '.1f')}  {detail}"
        )
    counts = {s: sum(r["state"] == s for r in rows) for s in STATES}
    lines.append(", ".join(f"{n} {s}" for s, n in counts.items() if n) or "no jobs yet")
    return "\n".join(lines)


def keep_summaries(rows: list[dict], root: str | Path, out: str | Path) -> list[Path]:
    """Copy each finished run's ``summary.json`` to the same place under ``out``.

    Only runs (never world models), only files that are new or differ; returns the written
    paths. A summary that is not strict JSON is refused by name, so the ledger stays readable
    by the report.
    """
    root, out = Path(root), Path(out)
    written = []
    for r in rows:
        if r["state"] != "finished" or r["algo"].startswith("world_model/"):
            continue
        source = Path(r["path"]) / "summary.json"
        target = out / Path(r["path"]).relative_to(root) / "summary.json"
        try:
            data = json.loads(source.read_text())
        except ValueError as e:
            raise ValueError(f"{source}: not JSON ({e}). Fix: rerun the job to rewrite it") from e
        if target.is_file() and json.loads(target.read_text()) == data:
            continue
        atomic_write_json(data, target)
        written.append(target)
    return written


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", help="the sweep's root= directory")
    parser.add_argument(
        "--keep",
        metavar="OUT",
        help="copy every finished run's summary.json to OUT/<task>/<algo>/seed_<S>/",
    )
    args = parser.parse_args(argv)
    root = Path(args.root)
    if not root.is_dir():
        parser.error(f"root={root}: no such directory. Fix: pass the root= of a sweep")
    if args.keep and Path(args.keep).resolve() == root.resolve():
        parser.error(f"--keep {args.keep}: is the root itself. Fix: name another directory")
    rows = sweep_status(root)
    print(format_status(rows))
    if args.keep:
        written = keep_summaries(rows, root, args.keep)
        print(f"kept {len(written)} new or changed summaries in {args.keep}")
    return rows


if __name__ == "__main__":
    main()
