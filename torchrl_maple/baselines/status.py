"""Where a benchmark sweep stands: one line per job directory under its root.

    python -m torchrl_maple.baselines.status DIR

A sweep at ``budget=cpu`` runs for a day; this reads what its jobs leave on disk, without
touching them, and prints for every ``DIR/<task>/<algo>/seed_<S>`` (and every world model):

* ``state``: ``finished`` (``summary.json`` / ``world_model.pt``), ``running`` (another process
  holds its ``.job.lock``: :func:`~torchrl_maple.baselines.sweep.lock_held`), ``stopped`` (a
  checkpoint or a summary marked stopped on NaN or an error, with its reason, nobody running
  it: the next sweep runs it again), ``started`` (a log, no
  checkpoint yet: the next sweep starts it again) or ``failed`` (its ``job.log`` ends in a
  traceback) or ``invalid`` (a summary that does not read, named in a warning);
* the last evaluation logged by the CSV logger (its epoch and normalized score) or, once
  finished, the summary's last and best normalized score, updates and seconds.

A sweep's root lives outside the repository and can be lost with its machine;
``--keep OUT`` copies every finished run's ``summary.json`` to
``OUT/<task>/<algo>/seed_<S>/summary.json`` (atomically, only where it is new or changed), so
the results ledger can be committed and the report rebuilt from it
(``python -m torchrl_maple.report OUT``).

Summaries, CSV logs and folder names are read through :mod:`torchrl_maple.summaries`: a
malformed one (a folder ``seed_abc``, a seed ``"abc"``, a non-numeric CSV) is named in a warning
and skipped, or refused with ``--strict`` (one line, exit status 2).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from torchrl_maple.baselines.sweep import lock_held
from torchrl_maple.errors import MapleError, ResultsError
from torchrl_maple.io import atomic_write_json
from torchrl_maple.summaries import (
    check_summary,
    folder_seed,
    read_eval_csv,
    read_json_object,
    summary_finished,
)
from torchrl_maple.validation import is_finite_number
from torchrl_maple.world_model.resume import FILENAME as TRAINING_CHECKPOINT

log = logging.getLogger(__name__)

STATES = ("finished", "running", "stopped", "started", "failed", "invalid")


def _last_eval(run: Path, strict: bool = False) -> tuple[int, float] | None:
    """(epoch, normalized score) of the last row of ``logs/*/scalars/eval/normalized_score.csv``
    (a malformed file: a warning, or raised with ``strict``)."""
    last = None
    for path in sorted(run.glob("logs/*/scalars/eval/normalized_score.csv")):
        rows = read_eval_csv(path, strict=strict)
        if rows:
            last = (int(rows[-1][0]), rows[-1][1])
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
    """One of :data:`STATES` for the job that writes ``directory / done_file`` (a summary marked
    stopped, or one that cannot be read, is not finished: the next sweep runs it again)."""
    done = directory / done_file
    if done_file == "summary.json" and summary_finished(done):
        return "finished"
    if done_file != "summary.json" and done.is_file():
        return "finished"
    if lock_held(directory):
        return "running"
    if done.is_file() or any((directory / "checkpoints" / n).is_file() for n in RESUMABLE):
        return "stopped"
    return "failed" if _failed(directory / "job.log") else "started"


def _job_dirs(root: Path, strict: bool):
    """``(folder, task, algo, seed, world_model)`` of every ``seed_<S>`` job folder; a folder
    not named ``seed_<int>`` is named in a warning and skipped (``strict``: raised)."""
    found = sorted(root.glob("*/*/seed_*")) + sorted(root.glob("*/world_models/*/seed_*"))
    for seed_dir in found:
        if not seed_dir.is_dir():
            continue
        parts = seed_dir.relative_to(root).parts
        world_model = parts[1] == "world_models"
        if world_model and len(parts) != 4:
            continue
        try:
            seed = folder_seed(seed_dir)
        except ResultsError as err:
            if strict:
                raise
            log.warning("skipped: %s", err)
            continue
        algo = f"world_model/{parts[2]}" if world_model else parts[1]
        yield seed_dir, parts[0], algo, seed, world_model


def sweep_status(root: str | Path, *, strict: bool = False) -> list[dict]:
    """Every job directory under ``root`` (runs and world models), in path order; summaries,
    CSV logs and folder names are read through :mod:`torchrl_maple.summaries` (a malformed one
    is named in a warning and shown as ``state`` reads it, or raised with ``strict``)."""
    root = Path(root)
    rows = []
    for seed_dir, task, algo, seed, world_model in _job_dirs(root, strict):
        done = "world_model.pt" if world_model else "summary.json"
        row = {
            "task": task,
            "algo": algo,
            "seed": seed,
            "state": job_state(seed_dir, done),
            "path": str(seed_dir),
        }
        summary_file = seed_dir / "summary.json"
        if not world_model and summary_file.is_file():
            s = _read(summary_file, strict)
            if s is not None and s.get("status") == "stopped":
                row["reason"] = s["reason"]
            if row["state"] == "finished" and s is not None:
                row.update(
                    last=s.get("last_normalized_score"),
                    best=s.get("best_normalized_score"),
                    updates=s.get("updates"),
                    seconds=_seconds(s),
                )
            elif s is None:  # named in the reader's warning; the next sweep runs it again
                row["state"] = "invalid"
        if not world_model and row["state"] != "finished":
            last = _last_eval(seed_dir, strict)
            if last is not None:
                row.update(eval_epoch=last[0], last=last[1])
        rows.append(row)
    return rows


def _read(path: Path, strict: bool) -> dict | None:
    """A run's summary, checked (:func:`~torchrl_maple.summaries.check_summary`; one without
    ``task`` and ``algo`` as it is); a malformed one is ``None`` after a warning, or raised."""
    try:
        data = read_json_object(path)
        return check_summary(data, path) or data
    except ResultsError as err:
        if strict:
            raise
        log.warning("skipped: %s", err)
        return None


def _seconds(summary: dict) -> float | None:
    seconds = summary.get("seconds")
    total = seconds.get("total") if isinstance(seconds, dict) else None
    return float(total) if is_finite_number(total) else None


def _num(x, fmt: str, width: int = 6) -> str:
    return ("-" if x is None else format(x, fmt)).rjust(width)


def _number(x):
    return x if is_finite_number(x) else None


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
        if r.get("reason"):
            detail = (detail + "; " if detail else "") + str(r["reason"]).splitlines()[0][:120]
        lines.append(
            f"{r['task']:<22} {r['algo']:<21} {r['seed']:>4}  {r['state']:<9} "
            f"{_num(_number(r.get('last')), '.1f')} {_num(_number(r.get('best')), '.1f')}  "
            f"{detail}"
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
        data = read_json_object(source)  # ResultsError naming the file
        check_summary(data, source)
        if target.is_file() and _same(target, data):
            continue
        atomic_write_json(data, target)
        written.append(target)
    return written


def _same(target: Path, data: dict) -> bool:
    try:
        return read_json_object(target) == data
    except ResultsError:
        return False


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", help="the sweep's root= directory")
    parser.add_argument(
        "--keep",
        metavar="OUT",
        help="copy every finished run's summary.json to OUT/<task>/<algo>/seed_<S>/",
    )
    parser.add_argument(
        "--strict", action="store_true", help="refuse a malformed summary, log or folder"
    )
    args = parser.parse_args(argv)
    root = Path(args.root)
    if not root.is_dir():
        parser.error(f"root={root}: no such directory. Fix: pass the root= of a sweep")
    if args.keep and Path(args.keep).resolve() == root.resolve():
        parser.error(f"--keep {args.keep}: is the root itself. Fix: name another directory")
    try:
        rows = sweep_status(root, strict=args.strict)
        print(format_status(rows))
        if args.keep:
            written = keep_summaries(rows, root, args.keep)
            print(f"kept {len(written)} new or changed summaries in {args.keep}")
    except MapleError as err:  # one line, exit status 2
        parser.error(str(err))
    return rows


if __name__ == "__main__":
    main()
