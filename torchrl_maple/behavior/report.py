"""What a person looks at after making behaviour policies and datasets: curves and a table.

The SAC runs of D4RL (Fu et al., 2020) are summarised by their learning curves (evaluation return
against environment steps, with the medium target the snapshots are picked by) and the datasets by
their behaviour return and D4RL normalized score per quality.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from torchrl_maple.behavior.manifest import MEDIUM_TARGETS, load_run_evals, select_snapshots


def plot_learning_curves(
    runs: Mapping[str, Sequence[dict]],
    path: str | os.PathLike,
    *,
    targets: Mapping[str, float] | None = None,
) -> Path:
    """One panel per env: evaluation return (mean +- std) against env steps, the medium target
    (dashed) and the snapshots a publish would pick (``medium`` and ``expert`` marked).

    Args:
        runs: ``{env_id: evals}``, the ``evals`` list of a run's ``evals.json``.
        path: the PNG to write (its folder is created).
        targets: ``{env_id: medium target}``; envs without one get no line or markers.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    targets = dict(targets or {})
    fig, axes = plt.subplots(1, len(runs), figsize=(4.6 * len(runs), 3.6), squeeze=False)
    for ax, (env_id, evals) in zip(axes[0], runs.items()):
        steps = np.array([e["step"] for e in evals], dtype=float)
        mean = np.array([e["return_mean"] for e in evals])
        std = np.array([e["return_std"] for e in evals])
        ax.plot(steps, mean, color="C0", label="evaluation return")
        ax.fill_between(steps, mean - std, mean + std, color="C0", alpha=0.25, lw=0)
        target = targets.get(env_id)
        if target is not None:
            ax.axhline(target, color="C3", ls="--", lw=1, label=f"medium target {target:.0f}")
            picked = select_snapshots(list(evals), target)["snapshots"]
            for name, color, size in (("medium", "C2", 11), ("expert", "C1", 6)):
                e = picked[name]  # the medium ring stays visible when expert is the same one
                ax.plot(e["step"], e["return_mean"], "o", color=color, ms=size, label=name)
        ax.set_title(env_id)
        ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:.0f}k")
        ax.set_xlabel("environment steps")
        ax.set_ylabel("return (stochastic actions)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def datasets_table(results: Sequence[dict]) -> str:
    """A markdown table of collected datasets (the ``datasets`` list of collect's summary).

    Examples:
        >>> row = {"env": "Hopper-v5", "quality": "medium", "size": 10, "episodes": 2,
        ...        "return_mean": 1500.0, "return_std": 20.0, "normalized_score": 46.7,
        ...        "steps_per_s": 3000.0}
        >>> print(datasets_table([row]).splitlines()[2])
        | Hopper-v5 | medium | 10 | 2 | 1500 +- 20 | 46.7 | 3,000 |
    """
    lines = [
        "| env | quality | transitions | episodes | return (mean +- std) "
        "| D4RL normalized score | steps/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        ret = "-"
        if r["return_mean"] is not None:
            ret = f"{round(r['return_mean'])} +- {round(r['return_std'])}"
        score = r.get("normalized_score")
        score = "-" if score is None else f"{round(score, 1) + 0.0:.1f}"  # + 0.0: no "-0.0"
        lines.append(
            f"| {r['env']} | {r['quality']} | {r['size']:,} | {r['episodes']} | {ret} "
            f"| {score} | {r['steps_per_s']:,.0f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> Path:
    """``python -m torchrl_maple.behavior.report RUN_DIR [RUN_DIR ...] --out curves.png``: one
    figure of the learning curves of several ``recipes/behavior.py`` runs (their ``evals.json``).
    """
    import argparse

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("behavior_learning_curves.png"))
    args = parser.parse_args(argv)
    runs = {}
    for run_dir in args.run_dirs:
        try:
            record = load_run_evals(run_dir)
        except FileNotFoundError as err:
            raise SystemExit(str(err)) from None
        runs[record["env_id"]] = record["evals"]
    return plot_learning_curves(runs, args.out, targets=MEDIUM_TARGETS)


if __name__ == "__main__":
    print(main())
