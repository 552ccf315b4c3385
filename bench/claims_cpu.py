"""The CPU-scale claims suite's report: convergence, deployment in changed worlds, claims (a)-(c).

The paper claims that MAPLE scores at least as well as MOPO on the offline tasks (Table 1) and
that the adaptable policy loses least when the dynamics change (Table 5), because its context
``z`` tells the worlds apart (Sec. 6.5, Fig. 11). This script reads a sweep root written by the
recipes (``ROOT/<task>/<algo>/seed_<seed>/summary.json``), and

1. marks each run converged when its last three evaluations lie within ``--tolerance``
   normalized points of each other (the suite's rule, fixed before the runs), and by a second
   rule that also reads the evaluations' precision: within ``max(--tolerance, 3.31 SE)``
   (``converged_within_noise``);
2. deploys every final policy in the original world and in each changed world of its env
   (``CLAIMS_CPU_WORLDS``): ``--episodes`` deterministic episodes, seeded ``--eval-seed + i``, one
   protocol for all; each result is cached beside the run (``eval/claims_<world>.json``), so a
   rerun only evaluates what is missing;
3. for the context-conditioned policies, records ``z`` along those episodes and measures how
   much of its variance lies between the worlds (the between-world share, per step), against
   the same share with the world labels shuffled;
4. writes ``results.md`` (mean +- std over seeds, IQM with a 95% stratified-bootstrap CI),
   ``curves_<task>.png``, ``claims.json`` and the claims' verdicts.

    python bench/claims_cpu.py ROOT --out docs/results/claims_cpu
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

import numpy as np
import torch

from torchrl_maple import keys as K
from torchrl_maple.data import normalized_score
from torchrl_maple.deploy import load_policy
from torchrl_maple.envs.perturb import CLAIMS_CPU_WORLDS, parse_perturbation, register_perturbed_env
from torchrl_maple.errors import ResultsError
from torchrl_maple.evaluation import evaluate, gym_env_factory, make_eval_env
from torchrl_maple.report import aggregate_rows
from torchrl_maple.summaries import read_summary

ALGO_ORDER = ("maple", "maple200", "mopo", "cql", "bc", "iql", "td3bc")
LABELS = {"maple": "MAPLE-20", "maple200": "MAPLE-200", "mopo": "MOPO", "cql": "CQL"}
LABELS.update(bc="BC", iql="IQL", td3bc="TD3+BC")
CONTEXT_STEPS = 50
"""Steps of each deployed episode over which the between-world share of ``z`` is averaged."""
SHARE_THRESHOLD = 0.25
"""Claim (c) holds where the mean between-world share over steps 5..50 is above this and above
the 99th percentile of the shuffled-label null (both fixed before the runs)."""


def find_runs(root: Path, tasks: list[str] | None = None) -> list[dict]:
    """Every finished run under ``root/<task>/<algo>/seed_<seed>/summary.json``; with ``tasks``,
    only those task folders (a task not found there is an error naming the ones that are)."""
    paths = sorted(root.glob("*/*/seed_*/summary.json"))
    if tasks:
        found = sorted({p.parents[2].name for p in paths})
        missing = [t for t in tasks if t not in found]
        if missing:
            raise ResultsError(
                root, f"has no runs of {missing}", f"choose --tasks among {found or 'none'}"
            )
        paths = [p for p in paths if p.parents[2].name in tasks]
    runs = []
    for path in paths:
        summary = read_summary(path, strict=True)
        if summary is None or summary.get("status", "finished") != "finished":
            continue
        runs.append({"dir": path.parent, "summary": summary})
    if not runs:
        raise ResultsError(root, "holds no finished run", "run the suite's sweeps first")
    return runs


def converged(curve: list[dict], tolerance: float) -> tuple[bool, float | None]:
    """The rule: the last three evaluations within ``tolerance`` normalized points."""
    scores = [p["normalized_score"] for p in curve if p.get("normalized_score") is not None]
    if len(scores) < 3:
        return False, None
    spread = max(scores[-3:]) - min(scores[-3:])
    return spread <= tolerance, spread


RANGE_OF_THREE_P95 = 3.31
"""The 95th percentile of the range of three draws of one normal distribution, in its stds."""


def return_stds(run_dir: Path, summary: dict) -> list[float | None]:
    """Each evaluation's episode-return std: the summary's ``curve[i].return_std``, else (runs
    written before the summary kept it) the logger's ``eval/return_std.csv``, row for row."""
    curve = summary.get("curve") or []
    stds = [p.get("return_std") for p in curve]
    if not curve or all(v is not None for v in stds):
        return stds
    csvs = sorted(run_dir.glob("logs/*/scalars/eval/return_std.csv"))
    if not csvs:
        return [None] * len(curve)
    rows = [line.split(",") for line in csvs[0].read_text().split()]
    values = [float(v) for _, v in rows]
    return values[-len(curve) :] if len(values) >= len(curve) else [None] * len(curve)


def score_per_return(curve: list[dict]) -> float | None:
    """Normalized points per unit of return, read off the curve (the score is linear in the
    return, whatever reference the run used)."""
    pts = [
        (p["return"], p["normalized_score"]) for p in curve if p.get("normalized_score") is not None
    ]
    if len(pts) < 2:
        return None
    (r0, s0), (r1, s1) = min(pts), max(pts)
    return None if r1 == r0 else (s1 - s0) / (r1 - r0)


def converged_within_noise(
    curve: list[dict], stds: list, episodes: int, tolerance: float
) -> tuple[bool, float | None, float | None]:
    """The second rule: the last three evaluations within ``max(tolerance, 3.31 SE)`` points,
    ``SE`` an ``episodes``-episode evaluation's standard error from their own episode spread
    (pooled). A policy whose expected score stands still passes 95 % of the time whatever the
    spread of its episodes; the first rule's fixed 5 points are below one SE for a policy
    whose episodes spread as BC's do on Pendulum. Returns ``(ok, spread, threshold)``."""
    last = [sd for sd in stds[-3:] if sd is not None]
    if len(last) < 3:
        return False, None, None
    unit = score_per_return(curve)  # None: a flat curve, no scale, and nothing moved
    se = 0.0 if unit is None else abs(unit) * math.sqrt(sum(sd * sd for sd in last) / 3)
    threshold = max(tolerance, RANGE_OF_THREE_P95 * se / math.sqrt(episodes))
    ok, spread = converged(curve, threshold)
    return ok, spread, (None if spread is None else threshold)


def _contexts(rollouts: list) -> np.ndarray | None:
    """``z`` ``[episodes, T, C]`` over the first steps every episode is still running."""
    traj = torch.cat(list(rollouts)) if len(rollouts) > 1 else rollouts[0]
    if K.CONTEXT not in traj.keys():
        return None
    steps = int(traj["valid"].reshape(traj.shape[0], -1).sum(-1).min())
    steps = max(1, min(CONTEXT_STEPS, steps))
    return traj[K.CONTEXT][:, :steps].float().numpy()


def deploy(run: dict, world: str, spec: str | None, args) -> dict:
    """The run's final policy in one world (cached in ``<run>/eval/claims_<world>.json``)."""
    cache = run["dir"] / "eval" / f"claims_{world}.json"
    ctx_cache = run["dir"] / "eval" / f"claims_{world}_context.npy"
    protocol = {"episodes": args.episodes, "seed": args.eval_seed, "deterministic": True}
    if cache.exists():
        out = json.loads(cache.read_text())
        if out.get("protocol") == protocol:
            out["context"] = np.load(ctx_cache) if ctx_cache.exists() else None
            return out
    policy = load_policy(run["dir"])
    env_id = policy.spec.env_id
    hidden = {policy.hidden_key: policy.hidden_shape} if policy.hidden_key else {}
    factory = gym_env_factory(
        register_perturbed_env(env_id, parse_perturbation(spec)), num_envs=args.episodes
    )
    env = make_eval_env(factory, hidden)
    try:
        result = evaluate(
            policy.module,
            env,
            args.episodes,
            seed=args.eval_seed,
            deterministic=True,
            env_id=env_id,
            keep_rollouts=True,
        )
    finally:
        env.close()
    returns = [float(r) for r in result["returns"]]
    mean = float(np.mean(returns))
    out = {
        "world": world,
        "perturb": spec,
        "env_id": env_id,
        "return": mean,
        "return_std": float(np.std(returns, ddof=1)) if len(returns) > 1 else 0.0,
        "normalized_score": float(normalized_score(mean, env_id)),
        "returns": returns,
        "protocol": protocol,
    }
    if not all(math.isfinite(r) for r in returns):
        raise ResultsError(cache, "a deployed return is not finite", "check the run's policy")
    cache.parent.mkdir(exist_ok=True)
    tmp = cache.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(cache)
    z = _contexts(result["rollouts"])
    if z is not None:
        np.save(ctx_cache, z)
    out["context"] = z
    return out


def between_share(z: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Between-world share of the variance of ``z`` ``[N, T, C]`` per step ``[T]``."""
    centre = z.mean(0, keepdims=True)
    total = ((z - centre) ** 2).sum(-1).mean(0)
    between = np.zeros_like(total)
    for world in np.unique(labels):
        part = z[labels == world]
        between += len(part) / len(z) * ((part.mean(0) - centre[0]) ** 2).sum(-1)
    return between / np.maximum(total, 1e-12)


def context_separation(contexts: dict[str, np.ndarray], seed: int = 0) -> dict:
    """The between-world share per step, its mean over steps 5..50 and a shuffled-label null."""
    worlds = list(contexts)
    steps = min(c.shape[1] for c in contexts.values())
    z = np.concatenate([contexts[w][:, :steps] for w in worlds])
    labels = np.concatenate([np.full(len(contexts[w]), i) for i, w in enumerate(worlds)])
    share = between_share(z, labels)
    rng = np.random.default_rng(seed)
    null = [between_share(z, rng.permutation(labels))[4:].mean() for _ in range(200)]
    mean = float(share[4:].mean())
    return {
        "worlds": worlds,
        "share_per_step": [round(float(s), 4) for s in share],
        "share_steps_5_50": mean,
        "null_p99": float(np.quantile(null, 0.99)),
        "separates": bool(mean > SHARE_THRESHOLD and mean > np.quantile(null, 0.99)),
    }


def world_aggregates(cells: list[dict], world: str) -> dict[str, dict]:
    """IQM and mean of the deployed scores in ``world`` over all (task-dataset, seed) runs, with
    95% stratified-bootstrap CIs: the report's rliable aggregation
    (:func:`torchrl_maple.report.aggregate_rows`), each cell read as a run's last score."""
    runs = [
        {
            "algo": c["algo"],
            "task": f"{c['task']}/{c['dataset']}",
            "seed": c["seed"],
            "last_normalized_score": c["score"],
        }
        for c in cells
        if c["world"] == world
    ]
    return {row["algo"]: row for row in aggregate_rows(runs)}


def _mean_std(values) -> str:
    if not values:
        return "-"
    std = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    return f"{np.mean(values):.1f} +- {std:.1f}"


def verdict(flags: list[bool]) -> str:
    if not flags:
        return "not tested"
    return "supported" if all(flags) else "not supported" if not any(flags) else "mixed"


def build(runs: list[dict], args) -> dict:
    cells, curves, contexts, runs_out = [], {}, {}, []
    for run in runs:
        s = run["summary"]
        env_id, algo, seed = s["env_id"], s["algo"], int(s["seed"])
        quality = s["task"].split("-", 1)[1] if "-" in s["task"] else s["task"]
        curve = s.get("curve") or []
        ok, spread = converged(curve, args.tolerance)
        ok_noise, _, threshold = converged_within_noise(
            curve,
            return_stds(run["dir"], s),
            int((s.get("protocol") or {}).get("episodes") or 10),
            args.tolerance,
        )
        worlds = {"original": None, **CLAIMS_CPU_WORLDS.get(env_id, {})}
        curves.setdefault(s["task"], {}).setdefault(algo, []).append(
            [(p["updates"], p["normalized_score"]) for p in curve]
        )
        runs_out.append(
            {
                "task": env_id,
                "dataset": quality,
                "algo": algo,
                "seed": seed,
                "converged": ok,
                "last3_spread": spread,
                "converged_within_noise": ok_noise,
                "noise_threshold": None if threshold is None else round(threshold, 2),
                "last_score": s.get("last_normalized_score"),
                "best_score": s.get("best_normalized_score"),
                "updates": s.get("updates"),
            }
        )
        for world, spec in worlds.items():
            out = deploy(run, world, spec, args)
            cells.append(
                {
                    "task": env_id,
                    "dataset": quality,
                    "algo": algo,
                    "seed": seed,
                    "world": world,
                    "perturb": spec,
                    "score": round(out["normalized_score"], 2),
                    "return": round(out["return"], 2),
                    "converged": ok,
                    "converged_within_noise": ok_noise,
                }
            )
            if out.get("context") is not None:
                contexts.setdefault((env_id, quality, algo, seed), {})[world] = out["context"]
            print(
                f"{s['task']:>28} {algo:>6} seed {seed} {world:>8}: {out['normalized_score']:6.1f}",
                file=sys.stderr,
            )
    separation = []
    for (env_id, quality, algo, seed), per_world in sorted(contexts.items()):
        if len(per_world) > 1:
            sep = context_separation(per_world, seed)
            separation.append(
                {"task": env_id, "dataset": quality, "algo": algo, "seed": seed, **sep}
            )
    return {"cells": cells, "runs": runs_out, "curves": curves, "separation": separation}


def claims(result: dict) -> dict:
    cells = result["cells"]

    def mean_score(task, dataset, algo, world):
        v = [
            c["score"]
            for c in cells
            if (c["task"], c["dataset"], c["algo"], c["world"]) == (task, dataset, algo, world)
        ]
        return float(np.mean(v)) if v else None

    pairs = sorted({(c["task"], c["dataset"]) for c in cells})
    a = []
    for task, dataset in pairs:
        m, o = (mean_score(task, dataset, x, "original") for x in ("maple", "mopo"))
        if m is not None and o is not None:
            a.append(m >= o)
    b = []
    for task, dataset in pairs:
        for world in [w for w in CLAIMS_CPU_WORLDS.get(task, {})]:
            loss = {}
            for algo in ALGO_ORDER:
                base, changed = (mean_score(task, dataset, algo, w) for w in ("original", world))
                if base is not None and changed is not None:
                    loss[algo] = base - changed
            if "maple" in loss and len(loss) > 1:
                b.append(all(loss["maple"] <= v for k, v in loss.items() if k != "maple"))
    c = [s["separates"] for s in result["separation"] if s["algo"] == "maple"]
    return {"a": verdict(a), "b": verdict(b), "c": verdict(c)}


def table(result: dict) -> str:
    cells = result["cells"]
    worlds = ["original", "harder", "easier"]
    lines = [
        "| task | dataset | algo | converged (within noise) | " + " | ".join(worlds) + " |",
        "|---|---|---|---|" + "---|" * len(worlds),
    ]
    keys = sorted(
        {(c["task"], c["dataset"], c["algo"]) for c in cells},
        key=lambda k: (k[0], k[1], ALGO_ORDER.index(k[2]) if k[2] in ALGO_ORDER else 99),
    )
    for task, dataset, algo in keys:
        runs = [
            r
            for r in result["runs"]
            if (r["task"], r["dataset"], r["algo"]) == (task, dataset, algo)
        ]
        row = [
            task,
            dataset,
            LABELS.get(algo, algo),
            f"{sum(r['converged'] for r in runs)}/{len(runs)} "
            f"({sum(bool(r.get('converged_within_noise')) for r in runs)}/{len(runs)})",
        ]
        for world in worlds:
            v = [
                c["score"]
                for c in cells
                if (c["task"], c["dataset"], c["algo"], c["world"]) == (task, dataset, algo, world)
            ]
            row.append(_mean_std(v))
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "IQM over all task-datasets and seeds, 95% stratified-bootstrap CI:",
        "",
        "| algo | " + " | ".join(worlds) + " |",
        "|---|" + "---|" * len(worlds),
    ]
    aggregates = {world: world_aggregates(cells, world) for world in worlds}
    for algo in [a for a in ALGO_ORDER if any(c["algo"] == a for c in cells)]:
        row = [LABELS.get(algo, algo)]
        for world in worlds:
            agg = aggregates[world].get(algo)
            row.append(
                "-"
                if agg is None
                else f"{agg['iqm']:.1f} [{agg['iqm_low']:.1f}, {agg['iqm_high']:.1f}]"
            )
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def plot_curves(result: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for task, per_algo in result["curves"].items():
        fig, ax = plt.subplots(figsize=(6, 3.6))
        for algo in [a for a in ALGO_ORDER if a in per_algo]:
            runs = [r for r in per_algo[algo] if r]
            n = min(len(r) for r in runs)
            x = np.array([p[0] for p in runs[0][:n]]) / 1000
            y = np.array([[p[1] for p in r[:n]] for r in runs])
            ax.plot(x, y.mean(0), label=f"{LABELS.get(algo, algo)} ({len(runs)} seeds)")
            if len(runs) > 1:
                ax.fill_between(x, y.min(0), y.max(0), alpha=0.2)
        ax.set(xlabel="updates (thousands)", ylabel="normalized score", title=task)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / f"curves_{task}.png", dpi=90)
        plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("root", type=Path, help="the sweep root (ROOT/<task>/<algo>/seed_<s>/)")
    parser.add_argument("--out", type=Path, required=True, help="folder for the report files")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--eval-seed", type=int, default=0)
    parser.add_argument("--tolerance", type=float, default=5.0)
    parser.add_argument(
        "--tasks", default=None, help="comma-separated task folders to report (default: all)"
    )
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error("--episodes must be at least 2")
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # one line per deployment
    chosen = [t.strip() for t in args.tasks.split(",") if t.strip()] if args.tasks else None
    result = build(find_runs(args.root, chosen), args)
    verdicts = claims(result)
    args.out.mkdir(parents=True, exist_ok=True)
    tasks = sorted({c["task"] for c in result["cells"]})
    payload = {
        "tasks": tasks,
        "algos": [a for a in ALGO_ORDER if any(c["algo"] == a for c in result["cells"])],
        "seeds": sorted({c["seed"] for c in result["cells"]}),
        "worlds": {t: ["original", *CLAIMS_CPU_WORLDS.get(t, {})] for t in tasks},
        "perturbations": {t: CLAIMS_CPU_WORLDS.get(t, {}) for t in tasks},
        "protocol": {
            "episodes": args.episodes,
            "seed": args.eval_seed,
            "deterministic": True,
            "converged_rule": f"last 3 evaluations within {args.tolerance} points",
            "converged_within_noise_rule": (
                f"last 3 evaluations within max({args.tolerance} points, "
                f"{RANGE_OF_THREE_P95} x the evaluation's standard error)"
            ),
        },
        "cells": result["cells"],
        "runs": result["runs"],
        "context_separation": result["separation"],
        "claims": verdicts,
    }
    (args.out / "claims.json").write_text(json.dumps(payload, indent=1) + "\n")
    (args.out / "results.md").write_text(table(result))
    plot_curves(result, args.out)
    print(json.dumps(verdicts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
