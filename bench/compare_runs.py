"""Learning curves of labelled groups of runs in one figure, and their last / best scores.

    python bench/compare_runs.py "smooth=RUN_A,RUN_B" "clipped=RUN_C,RUN_D" \\
        --title "MOPO on the oracle" --out curves.png [--ledger DIR]

Each argument is ``LABEL=DIR[,DIR...]``: the run folders (each with its ``summary.json``) that
share a label are drawn as one curve, their mean and a +- std band over the runs
(``torchrl_maple.report.plot_curves``, x = gradient updates). Prints one JSON object: per label
the runs' last and best normalized scores, the mean of their last five evaluations, and their
means. ``--ledger DIR`` also copies each ``summary.json`` to ``DIR/<label>/<run folder
name>/summary.json``, so a committed report keeps the numbers it was drawn from; in the copies
an absolute path (the dataset's, the run folder's) keeps only its last two parts, under ``ROOT/``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from torchrl_maple.io import atomic_write_json, atomic_write_with
from torchrl_maple.report import plot_curves


def parse_group(text: str) -> tuple[str, list[Path]]:
    label, sep, dirs = text.partition("=")
    if not sep or not label or not dirs:
        raise ValueError(f"{text!r}: expected LABEL=DIR[,DIR...]")
    paths = [Path(d) for d in dirs.split(",") if d]
    for p in paths:
        if not (p / "summary.json").is_file():
            raise ValueError(f"{p}: no summary.json there (is the run finished, the path right?)")
    return label, paths


def without_local_paths(value):
    """``value`` (parsed JSON) with each absolute path string written ``ROOT/<parent>/<name>``."""
    if isinstance(value, dict):
        return {k: without_local_paths(v) for k, v in value.items()}
    if isinstance(value, list):
        return [without_local_paths(v) for v in value]
    if isinstance(value, str) and value.startswith("/") and "\n" not in value:
        return "ROOT/" + "/".join(Path(value).parts[-2:])
    return value


def group_scores(summaries: list[dict]) -> dict:
    scores = [s["curve"][-1]["normalized_score"] for s in summaries]
    last5 = [float(np.mean([p["normalized_score"] for p in s["curve"][-5:]])) for s in summaries]
    best = [float(s["best_normalized_score"]) for s in summaries]
    return {
        "runs": len(summaries),
        "last": [round(float(x), 1) for x in scores],
        "best": [round(x, 1) for x in best],
        "last5_mean": [round(x, 1) for x in last5],
        "mean_last": round(float(np.mean(scores)), 1),
        "mean_best": round(float(np.mean(best)), 1),
        "mean_last5": round(float(np.mean(last5)), 1),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("groups", nargs="+", help="LABEL=DIR[,DIR...]")
    parser.add_argument("--title", default="runs")
    parser.add_argument("--out", required=True, help="the PNG to write")
    parser.add_argument("--ledger", default=None, help="copy the summaries here")
    args = parser.parse_args(argv)
    try:
        groups = [parse_group(g) for g in args.groups]
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    summaries, result = [], {}
    for label, paths in groups:
        runs = [json.loads((p / "summary.json").read_text()) for p in paths]
        result[label] = group_scores(runs)
        summaries += [{**s, "task": args.title, "algo": label, "status": "finished"} for s in runs]
        if args.ledger:
            for p, summary in zip(paths, runs):
                dest = Path(args.ledger) / label / p.name / "summary.json"
                atomic_write_json(without_local_paths(summary), dest)
    with tempfile.TemporaryDirectory() as tmp:
        (png,) = plot_curves(summaries, Path(tmp))
        atomic_write_with(args.out, lambda dest: shutil.copyfile(png, dest))
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
