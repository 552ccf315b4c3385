"""Multi-seed benchmark report: tables, aggregate metrics with rliable, learning curves.

    python -m torchrl_maple.report DIR --out OUT

reads every ``summary.json`` under ``DIR`` (one folder or several) that names its ``task`` and
``algo`` through the validating reader (:mod:`torchrl_maple.summaries`: each (task, algo, seed)
counted once, a malformed file named and skipped with a warning, or refused with ``--strict``)
and writes

* ``results.csv``: ``task,algo,n_seeds,last_mean,last_std,best_mean,best_std,budget,protocol``
  over the finished seeds (D4RL normalized scores; the sample std, ``ddof=1``, 0 for one seed); the
  runs of one cell must share their protocol (budget, evaluation seed, episodes, step limit,
  deterministic actions) unless ``--mix-protocols``;
* ``stopped.csv``: the runs that stopped on NaN or an error (never averaged), with the reason;
* ``results.md``: the same as a table (task rows, algorithm columns, ``mean +- std``), with the
  MAPLE paper's Table 1 cells (MAPLE, MOPO, MOPO-loose, BC, CQL; MAPLE-200 from its Table 4)
  beside ours, labelled as the paper's numbers on D4RL data;
* ``aggregate.csv``: ``algo,iqm,iqm_low,iqm_high,mean,mean_low,mean_high`` of the last
  normalized score over all (task, seed) runs, 95% stratified-bootstrap intervals (rliable,
  Agarwal et al. 2021);
* ``curves_<task>.png`` (mean and a +- std band over seeds, x = gradient updates) and
  ``aggregate.png`` (rliable's interval plot).

``--out`` is a folder (a report's files in it are rewritten, atomically); an existing file there
is refused unless ``--overwrite``. ``--reps`` is an integer in ``[1, 100000]``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from torchrl_maple.algorithms import sort_key
from torchrl_maple.errors import MapleError, ResultsError, ResultsNotFoundError
from torchrl_maple.io import atomic_write_with
from torchrl_maple.ranges import positive_int
from torchrl_maple.summaries import find_summaries, protocol_diffs, run_protocol

log = logging.getLogger(__name__)

COLUMNS = ("task", "algo", "n_seeds", "last_mean", "last_std", "best_mean", "best_std", "budget")
CSV_COLUMNS = (*COLUMNS, "protocol")
STOPPED_COLUMNS = ("task", "algo", "seed", "reason", "path")
MAX_REPS = 100_000
"""Most bootstrap resamples (each holds a seeds x tasks matrix per algorithm)."""
AGG_COLUMNS = ("algo", "iqm", "iqm_low", "iqm_high", "mean", "mean_low", "mean_high")

# MAPLE paper (Chen et al. 2021), Table 1 (MAPLE-200: Table 4): D4RL normalized scores at the
# last iteration (the paper ran D4RL's MuJoCo datasets; "mixed" is medium-replay).
# (mean, std or None).
PAPER_TABLE1 = {
    "walker2d-random": {
        "maple200": (22.1, 0.1),
        "maple": (21.7, 0.3),
        "mopo": (13.6, 2.6),
        "mopo_loose": (8.0, 5.4),
        "bc": (9.8, None),
        "cql": (7.0, None),
    },
    "walker2d-medium": {
        "maple200": (81.3, 0.1),
        "maple": (56.3, 10.6),
        "mopo": (11.8, 19.3),
        "mopo_loose": (32.6, 18.0),
        "bc": (6.6, None),
        "cql": (79.2, None),
    },
    "walker2d-medium-replay": {
        "maple200": (75.4, 0.9),
        "maple": (76.7, 3.8),
        "mopo": (39.0, 9.6),
        "mopo_loose": (35.7, 2.2),
        "bc": (11.3, None),
        "cql": (26.7, None),
    },
    "walker2d-medium-expert": {
        "maple200": (107.0, 0.8),
        "maple": (73.8, 8.0),
        "mopo": (44.6, 12.9),
        "mopo_loose": (66.7, 14.8),
        "bc": (6.4, None),
        "cql": (111.0, None),
    },
    "halfcheetah-random": {
        "maple200": (41.5, 3.6),
        "maple": (38.4, 1.3),
        "mopo": (35.4, 1.5),
        "mopo_loose": (35.4, 2.1),
        "bc": (2.1, None),
        "cql": (35.4, None),
    },
    "halfcheetah-medium": {
        "maple200": (48.5, 1.4),
        "maple": (50.4, 1.9),
        "mopo": (42.3, 1.6),
        "mopo_loose": (44.0, 1.6),
        "bc": (36.1, None),
        "cql": (44.4, None),
    },
    "halfcheetah-medium-replay": {
        "maple200": (69.5, 0.2),
        "maple": (59.0, 0.6),
        "mopo": (53.1, 2.0),
        "mopo_loose": (36.9, 15.0),
        "bc": (38.4, None),
        "cql": (46.2, None),
    },
    "halfcheetah-medium-expert": {
        "maple200": (55.4, 3.2),
        "maple": (63.5, 6.5),
        "mopo": (63.3, 38.0),
        "mopo_loose": (15.0, 6.0),
        "bc": (35.8, None),
        "cql": (62.4, None),
    },
    "hopper-random": {
        "maple200": (10.7, 0.2),
        "maple": (10.6, 0.1),
        "mopo": (11.7, 0.4),
        "mopo_loose": (10.6, 0.6),
        "bc": (1.6, None),
        "cql": (10.8, None),
    },
    "hopper-medium": {
        "maple200": (44.1, 2.6),
        "maple": (21.1, 1.2),
        "mopo": (28.0, 12.4),
        "mopo_loose": (16.9, 2.4),
        "bc": (29.0, None),
        "cql": (58.0, None),
    },
    "hopper-medium-replay": {
        "maple200": (85.0, 1.0),
        "maple": (87.5, 10.8),
        "mopo": (67.5, 24.7),
        "mopo_loose": (83.1, 6.5),
        "bc": (11.8, None),
        "cql": (48.6, None),
    },
    "hopper-medium-expert": {
        "maple200": (95.3, 7.3),
        "maple": (42.5, 4.1),
        "mopo": (23.7, 6.0),
        "mopo_loose": (25.1, 1.8),
        "bc": (111.9, None),
        "cql": (98.7, None),
    },
}
PAPER_LABEL = "paper, D4RL"


def load_summaries(
    root: str | Path | list, *, strict: bool = False, skipped: list | None = None
) -> list[dict]:
    """Every run summary under ``root`` (a folder or a list of folders), through the validating
    reader (:func:`torchrl_maple.summaries.find_summaries`): each (task, algo, seed) once, a
    malformed file named and skipped with a warning (``strict``: raised), finished and stopped
    runs alike (``status``)."""
    roots = list(root) if isinstance(root, (list, tuple)) else [root]
    for r in roots:
        if not Path(r).is_dir():
            raise ResultsNotFoundError(r, "no such results folder", "pass the sweep's root=DIR")
    return find_summaries(roots, strict=strict, skipped=skipped)


def finished(summaries: list[dict]) -> list[dict]:
    """The summaries of runs that finished (stopped runs are never averaged)."""
    return [s for s in summaries if s.get("status", "finished") == "finished"]


def check_protocols(summaries: list[dict]) -> None:
    """Each (task, algo) cell's runs share one protocol (budget, evaluation seed, episodes,
    step limit, deterministic actions: :data:`~torchrl_maple.summaries.PROTOCOL_KEYS`).

    Raises:
        ResultsError: naming the cell and every entry that differs, with the runs.
    """
    cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for s in finished(summaries):
        cells[(s["task"], s["algo"])].append(s)
    for (task, algo), runs in sorted(cells.items()):
        diffs = protocol_diffs((f"seed_{s['seed']}", run_protocol(s)) for s in runs)
        if diffs:
            raise ResultsError(
                f"{task}/{algo}",
                "its runs were trained or evaluated under different protocols, in "
                + "; ".join(diffs),
                "report each protocol from its own folder, or pass --mix-protocols "
                "(mix_protocols=True) to average them anyway",
            )


def _ordered(algos) -> list[str]:
    return sorted(set(algos), key=sort_key)  # the registry's order (torchrl_maple.algorithms)


def _stats(values: list[float]) -> tuple[float, float]:
    if not values:
        return math.nan, math.nan
    arr = np.asarray(values, dtype=float)
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else 0.0  # sample std


def _score(s: dict, key: str) -> float | None:
    value = s.get(f"{key}_normalized_score")
    return None if value is None else float(value)


def results_rows(summaries: list[dict]) -> list[dict]:
    """One row per (task, algo) of the finished runs: seeds, mean and std of the last and best
    normalized scores, and the cell's protocol (JSON)."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for s in finished(summaries):
        groups[(s["task"], s["algo"])].append(s)
    rows = []
    for task in sorted({t for t, _ in groups}):
        for algo in _ordered(a for t, a in groups if t == task):
            runs = groups[(task, algo)]
            last = [v for v in (_score(s, "last") for s in runs) if v is not None]
            best = [v for v in (_score(s, "best") for s in runs) if v is not None]
            budgets = sorted({str(s.get("budget")) for s in runs})
            stats = (*_stats(last), *_stats(best))
            row = dict(zip(COLUMNS, (task, algo, len(runs), *stats, "+".join(budgets))))
            protocols = sorted({json.dumps(run_protocol(s), sort_keys=True) for s in runs})
            row["protocol"] = " | ".join(protocols)
            rows.append(row)
    return rows


def _fmt(mean: float | None, std: float | None) -> str:
    if mean is None or not math.isfinite(mean):
        return "-"
    return f"{mean:.1f}" if std is None or not math.isfinite(std) else f"{mean:.1f} +- {std:.1f}"


def results_markdown(rows: list[dict]) -> str:
    """Task rows, one column per algorithm (``mean +- std`` of the last normalized score over
    seeds) and, beside each algorithm the MAPLE paper reports, its Table 1 (or 4) cell."""
    tasks = sorted({r["task"] for r in rows})
    algos = _ordered(r["algo"] for r in rows)
    cell = {(r["task"], r["algo"]): r for r in rows}
    header = ["task"]
    for algo in algos:
        header.append(algo)
        if any(algo in PAPER_TABLE1.get(t, {}) for t in tasks):
            header.append(f"{algo} ({PAPER_LABEL})")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for task in tasks:
        line = [task]
        for algo in algos:
            r = cell.get((task, algo))
            line.append("-" if r is None else _fmt(r["last_mean"], r["last_std"]))
            if f"{algo} ({PAPER_LABEL})" in header:
                paper = PAPER_TABLE1.get(task, {}).get(algo)
                line.append("-" if paper is None else _fmt(*paper))
        lines.append("| " + " | ".join(line) + " |")
    seeds = sorted({r["n_seeds"] for r in rows})
    budgets = sorted({r["budget"] for r in rows})
    lines += [
        "",
        f"Ours: D4RL normalized score at the last evaluation, mean +- sample std (ddof=1) over "
        f"{'/'.join(map(str, seeds))} seeds, budget {', '.join(budgets)}, on this project's "
        "v5 datasets. Columns marked '(paper, D4RL)' are the MAPLE paper's Table 1 numbers "
        "(MAPLE-200: its Table 4) "
        "(last iteration; the paper ran D4RL's MuJoCo datasets, which it calls v0, at its own "
        "budget), not results on these files.",
    ]
    return "\n".join(lines) + "\n"


def score_matrices(summaries: list[dict]) -> dict[str, np.ndarray]:
    """``{algo: [n_seeds, n_tasks]}`` of last normalized scores (the tasks every run of the algo
    covers, the seeds every such task has), as rliable expects."""
    per: dict[str, dict[str, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for s in finished(summaries):
        value = _score(s, "last")
        if value is not None:
            per[s["algo"]][s["task"]][int(s["seed"])] = value
    out = {}
    for algo in _ordered(per):
        tasks = sorted(per[algo])
        seeds = sorted(set.intersection(*(set(per[algo][t]) for t in tasks)))
        if seeds:
            out[algo] = np.array([[per[algo][t][s] for t in tasks] for s in seeds], dtype=float)
    return out


def _seeded_interval_estimates(rly, algo, matrix, fn, reps, seed):
    """rliable's bootstrap for one algorithm from its own stream seeded with ``seed``.

    rliable's ``StratifiedBootstrap`` draws its resamples from numpy's global RNG (its
    ``random_state`` argument does not reach them), so the global RNG is seeded here and
    restored afterwards: the same summaries give the same intervals, and a new run of one
    algorithm leaves the other algorithms' intervals as they were. ``random_state`` is still
    passed, so that a rliable which draws from it stays seeded too."""
    saved = np.random.get_state()
    try:
        np.random.seed(seed)
        return rly.get_interval_estimates(
            {algo: matrix}, fn, reps=reps, random_state=np.random.RandomState(seed)
        )
    finally:
        np.random.set_state(saved)


def aggregate_rows(summaries: list[dict], *, reps: int = 2000, seed: int = 0) -> list[dict]:
    """IQM and mean over all (task, seed) runs, 95% stratified bootstrap CIs (rliable)."""
    from rliable import library as rly
    from rliable import metrics

    matrices = score_matrices(summaries)
    if not matrices:
        return []

    def fn(x):
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        points, intervals = {}, {}
        for algo, matrix in matrices.items():
            point, interval = _seeded_interval_estimates(rly, algo, matrix, fn, reps, seed)
            points.update(point)
            intervals.update(interval)
    rows = []
    for algo in matrices:
        (iqm, mean), ci = points[algo], intervals[algo]
        rows.append(
            dict(
                zip(
                    AGG_COLUMNS,
                    (
                        algo,
                        float(iqm),
                        float(ci[0, 0]),
                        float(ci[1, 0]),
                        float(mean),
                        float(ci[0, 1]),
                        float(ci[1, 1]),
                    ),
                )
            )
        )
    return rows


def _write_text(path: Path, text: str) -> Path:
    return atomic_write_with(path, lambda tmp: tmp.write_text(text))


def _write_csv(path: Path, columns, rows: list[dict]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow(
            {
                k: ("" if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in row.items()
            }
        )
    _write_text(path, buffer.getvalue())


def _save_figure(fig, path: Path, **kwargs) -> Path:
    return atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", **kwargs))


def plot_curves(summaries: list[dict], out: Path) -> list[Path]:
    """``curves_<task>.png``: per algorithm, mean and +- std band over seeds vs updates."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for task in sorted({s["task"] for s in finished(summaries)}):
        fig, ax = plt.subplots(figsize=(6, 4))
        runs = [s for s in finished(summaries) if s["task"] == task]
        for algo in _ordered(s["algo"] for s in runs):
            curves = [_curve(s) for s in runs if s["algo"] == algo]
            curves = [c for c in curves if c is not None]
            if not curves:
                continue
            grid = np.unique(np.concatenate([c[0] for c in curves]))
            ys = np.stack([np.interp(grid, x, y) for x, y in curves])
            mean, std = ys.mean(0), ys.std(0, ddof=1) if len(ys) > 1 else np.zeros(grid.shape)
            ax.plot(grid, mean, label=f"{algo} ({len(curves)})")
            ax.fill_between(grid, mean - std, mean + std, alpha=0.2)
        ax.set(xlabel="gradient updates", ylabel="D4RL normalized score", title=task)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"curves_{task}.png"
        _save_figure(fig, path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def _curve(s: dict):
    points = [p for p in s.get("curve") or [] if p.get("normalized_score") is not None]
    if not points:
        return None
    x = np.array([p.get("updates", p.get("epoch", 0)) for p in points], dtype=float)
    return x, np.array([p["normalized_score"] for p in points], dtype=float)


def plot_aggregate(rows: list[dict], out: Path) -> Path | None:
    """``aggregate.png``: rliable's interval plot of IQM and mean."""
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    algos = [r["algo"] for r in rows]
    points = {r["algo"]: np.array([r["iqm"], r["mean"]]) for r in rows}
    cis = {
        r["algo"]: np.array([[r["iqm_low"], r["mean_low"]], [r["iqm_high"], r["mean_high"]]])
        for r in rows
    }
    fig, _ = plot_utils.plot_interval_estimates(
        points,
        cis,
        metric_names=["IQM", "Mean"],
        algorithms=algos,
        xlabel="D4RL normalized score",
    )
    path = out / "aggregate.png"
    _save_figure(fig, path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def check_out(out: str | Path, *, overwrite: bool = False) -> Path:
    """The report's folder: a folder (new, or a report's, whose files are rewritten); an
    existing file there is refused unless ``overwrite`` (then it is replaced by the folder).

    Raises:
        ResultsError: ``out`` is an existing file (without ``overwrite``) or not writable.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        if not overwrite:
            raise ResultsError(
                out,
                "--out names an existing file; the report is a folder of files",
                "name a folder (new or a report's) with --out, or pass --overwrite to replace "
                "the file",
            )
        out.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ResultsError(
            out,
            f"cannot create the report folder ({err})",
            "name a folder you can write with --out",
        ) from None
    return out


def stopped_markdown(summaries: list[dict]) -> str:
    """The runs that stopped (on NaN or an error), left out of every average, with why."""
    stopped = [s for s in summaries if s.get("status") == "stopped"]
    if not stopped:
        return ""
    lines = ["", f"Stopped runs, not in the averages ({len(stopped)}):", ""]
    for s in sorted(stopped, key=lambda s: (s["task"], s["algo"], s["seed"])):
        reason = str(s.get("reason") or "").splitlines()[0][:200]
        lines.append(f"- {s['task']} / {s['algo']} / seed {s['seed']}: {reason}")
    return "\n".join(lines) + "\n"


def write_report(
    root: str | Path | list,
    out: str | Path,
    *,
    reps: int = 2000,
    strict: bool = False,
    overwrite: bool = False,
    mix_protocols: bool = False,
) -> dict:
    """Write every file of the report into ``out``; returns ``{name: path}``.

    Every argument is checked before any file is read or written: ``reps`` an integer in
    ``[1, MAX_REPS]``, ``out`` a folder (:func:`check_out`). Malformed summaries are skipped
    with a warning (``strict``: raised), stopped runs are listed in ``results.md`` and
    ``stopped.csv`` but never averaged, and a cell whose runs differ in protocol is refused
    unless ``mix_protocols`` (:func:`check_protocols`).
    """
    positive_int("reps", reps, maximum=MAX_REPS)  # ConfigError
    summaries = load_summaries(root, strict=strict)
    if not finished(summaries):
        stopped = len(summaries)
        raise ResultsError(
            root,
            "no summary.json of a finished run (with 'task' and 'algo') under it"
            + (f" ({stopped} stopped)" if stopped else ""),
            "run the recipes first (a multirun: recipes/maple.py -m ... hydra.sweep.dir=DIR)",
        )
    if not mix_protocols:
        check_protocols(summaries)
    out = check_out(out, overwrite=overwrite)
    rows = results_rows(summaries)
    stopped = [s for s in summaries if s.get("status") == "stopped"]
    files = {
        "results.csv": out / "results.csv",
        "results.md": out / "results.md",
        "aggregate.csv": out / "aggregate.csv",
        "stopped.csv": out / "stopped.csv",
    }
    _write_csv(files["results.csv"], CSV_COLUMNS, rows)
    _write_text(files["results.md"], results_markdown(rows) + stopped_markdown(summaries))
    _write_csv(files["stopped.csv"], STOPPED_COLUMNS, [{**s, "path": s["_path"]} for s in stopped])
    agg = aggregate_rows(summaries, reps=reps)
    _write_csv(files["aggregate.csv"], AGG_COLUMNS, agg)
    for path in plot_curves(summaries, out):
        files[path.name] = path
    agg_plot = plot_aggregate(agg, out)
    if agg_plot is not None:
        files[agg_plot.name] = agg_plot
    if stopped:
        log.warning("%d stopped run(s) left out of the averages (see results.md)", len(stopped))
    return files


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="+", help="folder(s) searched for summary.json files")
    parser.add_argument("--out", default=None, help="output folder (default: ROOT/report)")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--strict", action="store_true", help="refuse a malformed summary")
    parser.add_argument("--overwrite", action="store_true", help="replace a file at --out")
    parser.add_argument(
        "--mix-protocols", action="store_true", help="average runs of different protocols"
    )
    args = parser.parse_args(argv)
    out = args.out if args.out is not None else str(Path(args.root[0]) / "report")
    try:
        return write_report(
            args.root,
            out,
            reps=args.reps,
            strict=args.strict,
            overwrite=args.overwrite,
            mix_protocols=args.mix_protocols,
        )
    except MapleError as err:  # one line, exit status 2 (the library keeps hydra's cli out)
        parser.error(str(err))


if __name__ == "__main__":
    main()
