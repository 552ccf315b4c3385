"""One validating reader for what runs leave on disk: summaries, evaluation files, run folders.

The report (:mod:`torchrl_maple.report`), the status view (``python -m
torchrl_maple.summaries status ROOT``: :func:`run_states`) and a multirun job (is it
finished?) read
``summary.json`` files, evaluation files (``eval/*.json``, the CSV logger's
``scalars/eval/*.csv``) and run folders (``<task>/<algo>/seed_<S>``) only through this module.
A file a hand, a crash or another version damaged (not JSON, not an object, a seed ``"abc"`` or
``null``, a ``curve`` that is not a list of numbers, NaN, a folder ``seed_abc``, a non-numeric
CSV) is a :class:`~torchrl_maple.errors.ResultsError` naming the file, what is wrong and the fix.
With ``strict=False`` (the default) it is logged as a warning and skipped, so one bad file does
not hide the others; with ``strict=True`` it is raised.

A summary's ``status`` is ``"finished"`` or ``"stopped"`` (a run that stopped on NaN or an
error: ``reason`` says why; older files mark it with a ``stopped`` entry). A stopped run is
never counted as finished: the sweep runs it again and the report lists it apart.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import re
from collections.abc import Iterable
from pathlib import Path

from torchrl_maple.errors import ResultsError
from torchrl_maple.ranges import is_finite_number

log = logging.getLogger(__name__)

STATUSES = ("finished", "stopped")
SCORE_KEYS = ("last_normalized_score", "best_normalized_score", "last_return", "best_return")
SEED_FOLDER = re.compile(r"^seed_(?P<seed>\d+)$")
FIX = "rerun that run to rewrite the file, or move it out of the results folder"


def _skip(err: ResultsError, strict: bool, skipped: list | None) -> None:
    """Raise ``err`` (``strict``) or log it and note it in ``skipped``."""
    if strict:
        raise err
    log.warning("skipped: %s", err)
    if skipped is not None:
        skipped.append(err)


def read_json_object(path: str | os.PathLike, *, what: str = "summary") -> dict:
    """The JSON object in ``path``.

    Raises:
        ResultsError: unreadable, not JSON, or JSON that is not an object.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())  # NaN parses: the checks name the entry holding it
    except (OSError, UnicodeDecodeError, ValueError) as err:
        problem = f"not a JSON {what} ({type(err).__name__}: {err})".splitlines()[0]
        raise ResultsError(path, problem, FIX) from None
    if not isinstance(data, dict):
        raise ResultsError(path, f"not a JSON {what}: holds a {type(data).__name__}", FIX)
    return data


def folder_seed(folder: str | os.PathLike) -> int:
    """The ``S`` of a run folder ``seed_<S>`` (an integer >= 0).

    Raises:
        ResultsError: the folder is not named ``seed_<int>``.
    """
    match = SEED_FOLDER.match(Path(folder).name)
    if match is None:
        raise ResultsError(
            folder, "a run folder must be named seed_<int>", "rename it, or move it out"
        )
    return int(match["seed"])


def _is_seed(value) -> bool:
    return is_finite_number(value) and int(value) == value and value >= 0


def _check_curve(path: Path, curve) -> None:
    if curve is None:
        return
    if not isinstance(curve, list):
        raise ResultsError(path, f"curve={curve!r:.60} is not a list of points", FIX)
    for i, point in enumerate(curve):
        if not isinstance(point, dict):
            raise ResultsError(path, f"curve[{i}]={point!r:.60} is not an object", FIX)
        for key in ("normalized_score", "return", "updates", "epoch"):
            value = point.get(key)
            if value is not None and not is_finite_number(value):
                raise ResultsError(path, f"curve[{i}].{key}={value!r} is not a finite number", FIX)


def _status(path: Path, data: dict) -> tuple[str, str | None]:
    status = data.get("status")
    reason = data.get("reason", data.get("stopped"))
    if status is None:
        status = "stopped" if data.get("stopped") else "finished"
    if status not in STATUSES:
        raise ResultsError(path, f"status={status!r} is not one of {list(STATUSES)}", FIX)
    if status == "stopped":
        reason = str(reason) if reason else "no reason recorded"
    return status, reason


def check_summary(data: dict, path: str | os.PathLike = "summary.json") -> dict | None:
    """A checked copy of one run's summary, with ``_path``, ``status`` and ``reason``; ``None``
    for a summary that is no benchmark run's (neither ``task`` nor ``algo``: a world model's).

    ``seed`` is the summary's (an int >= 0; it must match a ``seed_<S>`` folder holding it) or,
    when missing, the folder's; scores are ``null`` or finite numbers; ``curve`` a list of
    points with finite numbers; ``budget`` a name or ``null``; ``protocol`` an object.

    Raises:
        ResultsError: naming the file, the entry, its value and the fix.
    """
    path = Path(path)
    task, algo = data.get("task"), data.get("algo")
    if task is None and algo is None:
        return None
    for key, value in (("task", task), ("algo", algo)):
        if not isinstance(value, str) or not value:
            raise ResultsError(path, f"{key}={value!r} is not a name", FIX)
    seed = data.get("seed")
    parent = path.parent.name
    if parent.startswith("seed_"):
        from_folder = folder_seed(path.parent)
        seed = from_folder if seed is None and "seed" not in data else seed
        if _is_seed(seed) and int(seed) != from_folder:
            raise ResultsError(path, f"seed={seed!r} but its folder is {parent}", FIX)
    if not _is_seed(seed):
        raise ResultsError(path, f"seed={seed!r} is not an integer >= 0", FIX)
    for key in SCORE_KEYS:
        value = data.get(key)
        if value is not None and not is_finite_number(value):
            raise ResultsError(path, f"{key}={value!r} is not a finite number", FIX)
    _check_curve(path, data.get("curve"))
    budget = data.get("budget")
    if budget is not None and not isinstance(budget, str):
        raise ResultsError(path, f"budget={budget!r} is not a name", FIX)
    protocol = data.get("protocol")
    if protocol is not None and not isinstance(protocol, dict):
        raise ResultsError(path, f"protocol={protocol!r:.60} is not an object", FIX)
    status, reason = _status(path, data)
    return {**data, "seed": int(seed), "status": status, "reason": reason, "_path": str(path)}


def read_summary(
    path: str | os.PathLike, *, strict: bool = False, skipped: list | None = None
) -> dict | None:
    """:func:`check_summary` of the file at ``path``; a malformed one is skipped (``None``,
    a warning) or, with ``strict``, raised."""
    try:
        return check_summary(read_json_object(path), path)
    except ResultsError as err:
        _skip(err, strict, skipped)
        return None


def run_key(summary: dict) -> tuple[str, str, int]:
    """``(task, algo, seed)``: what identifies a run across folders and ledgers."""
    return summary["task"], summary["algo"], int(summary["seed"])


def find_summaries(
    roots: str | os.PathLike | Iterable[str | os.PathLike],
    *,
    strict: bool = False,
    skipped: list | None = None,
) -> list[dict]:
    """Every run summary under ``roots`` (one folder or several), each run once.

    Runs are keyed by :func:`run_key`: a file reached twice (a folder given twice, a folder
    inside another) counts once, and so does a copy with the same content (a ledger beside its
    sweep); two different summaries of one run are a conflict, skipped (or raised) by name.
    """
    roots = [roots] if isinstance(roots, (str, os.PathLike)) else list(roots)
    seen_files: set[str] = set()
    runs: dict[tuple, dict] = {}
    for root in roots:
        for path in sorted(Path(root).rglob("summary.json")):
            real = os.path.realpath(path)
            if real in seen_files:
                continue
            seen_files.add(real)
            summary = read_summary(path, strict=strict, skipped=skipped)
            if summary is None:
                continue
            key = run_key(summary)
            old = runs.get(key)
            if old is None:
                runs[key] = summary
            elif _content(old) != _content(summary):
                problem = (
                    f"a second, different summary of run {'/'.join(map(str, key))} "
                    f"(the first is {old['_path']})"
                )
                _skip(ResultsError(path, problem, "keep one of the two"), strict, skipped)
    return list(runs.values())


def _content(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "_path"}


def recipe_finished(summary: dict) -> bool:
    """Whether a run's summary is the one its recipe wrote at the end: ``status: finished``
    (older summaries have no status, but a ``resolved_config``), not marked ``stopped``; the
    trainer's own summary, written before the recipe finished the run, is not."""
    status = summary.get("status")
    done = status == "finished" or (status is None and "resolved_config" in summary)
    return done and not summary.get("stopped")


def summary_finished(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a finished run's summary: it exists, reads as a JSON object and is
    not marked stopped (a damaged or stopped one means: run the job again)."""
    if not os.path.isfile(path):
        return False
    try:
        data = read_json_object(path)
        return _status(Path(path), data)[0] == "finished"
    except ResultsError:
        return False


def read_eval_csv(
    path: str | os.PathLike, *, strict: bool = False, skipped: list | None = None
) -> list[tuple[float, float]] | None:
    """``[(step, value), ...]`` of a TorchRL CSV logger file (``step,value`` rows, finite
    numbers); a malformed file is skipped (``None``, a warning) or, with ``strict``, raised."""
    path = Path(path)
    rows = []
    try:
        with open(path, newline="") as f:
            for i, row in enumerate(csv.reader(f)):
                if not row:
                    continue
                try:
                    step, value = float(row[0]), float(row[1])
                except (ValueError, IndexError):
                    raise ResultsError(
                        path, f"row {i + 1} {row!r:.60} is not 'step,value'", FIX
                    ) from None
                if not (math.isfinite(step) and math.isfinite(value)):
                    raise ResultsError(path, f"row {i + 1} {row!r:.60} is not finite", FIX)
                rows.append((step, value))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        _skip(ResultsError(path, f"unreadable CSV ({err})", FIX), strict, skipped)
        return None
    except ResultsError as err:
        _skip(err, strict, skipped)
        return None
    return rows


EVALUATION_NUMBERS = ("return", "return_std", "normalized_score")


def read_evaluation(
    path: str | os.PathLike, *, strict: bool = False, skipped: list | None = None
) -> dict | None:
    """An evaluation file (``recipes/evaluate.py``'s ``eval/<name>.json``): an object whose
    ``return``, ``return_std`` and ``normalized_score`` are ``null`` or finite numbers and whose
    ``episodes`` is an integer >= 1; skipped (``None``, a warning) or, with ``strict``, raised."""
    try:
        data = read_json_object(path, what="evaluation")
        for key in EVALUATION_NUMBERS:
            value = data.get(key)
            if value is not None and not is_finite_number(value):
                raise ResultsError(path, f"{key}={value!r} is not a finite number", FIX)
        episodes = data.get("episodes")
        if not (_is_seed(episodes) and episodes >= 1):
            raise ResultsError(path, f"episodes={episodes!r} is not an integer >= 1", FIX)
    except ResultsError as err:
        _skip(err, strict, skipped)
        return None
    return data


PROTOCOL_KEYS = ("seed", "episodes", "max_steps", "deterministic", "budget")
"""What makes two evaluations comparable: the evaluation seed, the episodes, the step limit,
deterministic actions, and the training budget."""


def run_protocol(summary: dict) -> dict:
    """A run's protocol: its ``protocol`` entry (written by the recipes) and its ``budget``."""
    return {**(summary.get("protocol") or {}), "budget": summary.get("budget")}


def protocol_diffs(items: Iterable[tuple[str, dict]]) -> list[str]:
    """``"key: a (where), b (where)"`` for each key of :data:`PROTOCOL_KEYS` with more than one
    value among the ``(where, protocol)`` items; a key a protocol does not record is not
    compared (files written before protocols were recorded; :func:`run_protocol` always
    records the budget)."""
    items = list(items)
    diffs = []
    for key in PROTOCOL_KEYS:
        values: dict[str, str] = {}
        for where, protocol in items:
            if key in protocol:
                values.setdefault(repr(protocol[key]), where)
        if len(values) > 1:
            diffs.append(f"{key}: " + ", ".join(f"{v} ({w})" for v, w in values.items()))
    return diffs


RUN_STATES = ("finished", "stopped", "running", "invalid")
"""A run folder's state as its ``summary.json`` tells it (:func:`run_states`)."""


def run_states(root: str | os.PathLike, *, strict: bool = False) -> list[dict]:
    """One row per run folder ``root/<task>/<algo>/seed_<S>`` (a hydra multirun's
    ``hydra.sweep.dir``): ``{task, algo, seed, state, last, best, reason, path}``.

    ``state`` comes from the folder's ``summary.json`` only: ``finished``; ``stopped`` (NaN or
    an error, with its ``reason``: rerunning the sweep resumes it); ``running`` (no summary yet:
    the job is in progress, or was killed and rerunning the sweep resumes it); ``invalid`` (a
    summary that does not read: a warning, or raised with ``strict``). A folder not named
    ``seed_<int>`` is named in a warning and skipped (raised with ``strict``).
    """
    rows = []
    for run in sorted(p for p in Path(root).glob("*/*/seed_*") if p.is_dir()):
        try:
            seed = folder_seed(run)
        except ResultsError as err:
            _skip(err, strict, None)
            continue
        row = dict(task=run.parent.parent.name, algo=run.parent.name, seed=seed, state="running")
        row.update(last=None, best=None, reason=None, path=str(run))
        path = run / "summary.json"
        if path.is_file():
            try:
                data = read_json_object(path)
                summary = check_summary(data, path) or data  # no task/algo: a trainer's own
                status, reason = _status(path, summary)
            except ResultsError as err:
                _skip(err, strict, None)
                status, reason, summary = "invalid", None, {}
            row.update(state=status, reason=reason)
            row.update(last=summary.get("last_normalized_score"))
            row.update(best=summary.get("best_normalized_score"))
        rows.append(row)
    return rows


def format_states(rows: list[dict]) -> str:
    """The status view's text: one line per run, then the count of each state."""

    def score(value) -> str:
        return "-" if value is None else f"{value:.1f}"

    lines = []
    for r in rows:
        line = f"{r['task']}/{r['algo']}/seed_{r['seed']}: {r['state']}"
        if r["state"] == "finished":
            line += f" (last {score(r['last'])}, best {score(r['best'])})"
        elif r["reason"]:
            line += f" ({r['reason']})"
        lines.append(line)
    counts = [f"{sum(r['state'] == s for r in rows)} {s}" for s in RUN_STATES]
    lines.append(", ".join(counts) if rows else "no run folders <task>/<algo>/seed_<S>")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    """``python -m torchrl_maple.summaries status ROOT [--strict]``: where a sweep stands."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m torchrl_maple.summaries", description="where a sweep's runs stand"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    status = sub.add_parser("status", help="finished/stopped/running/invalid per run folder")
    status.add_argument("root", help="the sweep's hydra.sweep.dir")
    status.add_argument("--strict", action="store_true", help="refuse a malformed file")
    args = parser.parse_args(argv)
    if not Path(args.root).is_dir():
        parser.error(f"{args.root}: no such folder")
    try:
        rows = run_states(args.root, strict=args.strict)
    except ResultsError as err:  # one line, exit status 2
        parser.error(str(err))
    print(format_states(rows))
    return rows


__all__ = [
    "PROTOCOL_KEYS",
    "RUN_STATES",
    "format_states",
    "run_states",
    "protocol_diffs",
    "run_protocol",
    "check_summary",
    "find_summaries",
    "folder_seed",
    "read_eval_csv",
    "read_evaluation",
    "read_json_object",
    "read_summary",
    "recipe_finished",
    "run_key",
    "summary_finished",
]


if __name__ == "__main__":
    main()
