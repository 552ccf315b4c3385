"""This project's baselines beside d3rlpy's on one HDF5 file, seeds and evaluation protocol.

    pip install -e .[bench]        # d3rlpy (optional; see docs/baselines.md for the install)
    python bench/vs_d3rlpy.py --dataset hopper-medium.hdf5 --task hopper-medium \\
        [--algos iql,td3bc,bc,cql] [--seeds 0,1] [--updates 20000] [--eval-every 5000] \\
        [--episodes 10] [--libs ours,d3rlpy] [--out DIR]

Both sides train on the same transitions (the file read by ``torchrl_maple.data.read_d4rl``) and
are evaluated by the same function, ``torchrl_maple.evaluation.evaluate``: deterministic actions,
``--episodes`` episodes of the dataset's env seeded from 10,000, D4RL normalized score. Ours is
``make_baseline`` with the settings ``recipes/offline.py task=<task>`` composes (the algo file
and ``recipes/config/baseline/<algo>/<task>.yaml``) in ``BaselineTrainer``; d3rlpy's are its
algorithms with the settings of its reproduction scripts (``d3rlpy_config``). One thread. Writes
``DIR/results.json`` (every curve, the training CPU seconds per update) and ``DIR/table.md``
(per algo: the normalized score at each evaluation, one column per library, seeds averaged),
and prints the table; ``--cost-updates N`` adds each side's process-time ms per bare update
(ours: ``bench/baselines.py``'s lean path; d3rlpy: ``update`` on sampled batches) and the ratio.

``--resume`` keeps the finished runs in ``DIR`` and continues a killed run from its last
evaluation: ours from its checkpoint (``BaselineTrainer``: weights, optimiser, RNG, curve),
d3rlpy's from its saved weights and optimiser states (``run_d3rlpy``). Each run writes its entry
to ``DIR/<lib>_<algo>_<seed>/result.json`` as it ends, so two processes may share ``DIR`` with
``--resume``, one per library on its own core, and the one that ends last writes the table of
both (``--libs ours`` and ``--libs d3rlpy`` side by side). ``--report-only`` trains nothing and
writes the table and verdicts of the runs finished in ``DIR`` so far.
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule

from torchrl_maple import keys as K
from torchrl_maple.data import read_d4rl
from torchrl_maple.data.checks import check_dataset_env, check_env_id
from torchrl_maple.errors import ConfigError, MapleError
from torchrl_maple.evaluation import evaluate, gym_env_factory
from torchrl_maple.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from torchrl_maple.ranges import comma_names, int_list

ROOT = Path(__file__).resolve().parents[1]
EVAL_SEED = 10_000
ALGOS = ("iql", "td3bc", "bc", "cql")
"""The baselines both libraries run (``d3rlpy_config``)."""
LIB_NAMES = {"ours": "this project", "d3rlpy": "d3rlpy"}


def our_hparams(algo: str, task: str | None) -> dict:
    """``cfg.algo.hparams`` of ``recipes/offline.py algo=<algo> task=<task>``."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    overrides = [f"algo={algo}"] + ([f"task={task}"] if task else [])
    try:
        with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
            cfg = compose("offline", overrides=overrides)
    except Exception as err:  # hydra's MissingConfigException, ConfigCompositionException
        raise ConfigError(
            "--task",
            task,
            f"recipes/offline.py does not compose with it ({type(err).__name__})",
            f"pass one of {', '.join(known_tasks())}, or leave --task out",
        ) from None
    return OmegaConf.to_container(cfg.algo.hparams, resolve=True)


def known_tasks() -> list[str]:
    """The task files of the recipes (``recipes/config/task/<task>.yaml``)."""
    return sorted(f.stem for f in (ROOT / "recipes" / "config" / "task").glob("*.yaml"))


def check_arguments(args) -> tuple[list[str], list[str], list[int]]:
    """Every argument checked before any work (the dataset read, a run): the algorithms, the
    libraries, the seeds, the counts, the task's settings and d3rlpy's install. Returns the
    algorithms, the libraries and the seeds; raises :class:`ConfigError` naming the flag."""
    if args.updates < 1 or args.eval_every < 1 or args.updates % args.eval_every:
        raise ConfigError(
            "--updates",
            args.updates,
            f"must be a positive multiple of --eval-every ({args.eval_every})",
            "e.g. --updates 20000 --eval-every 5000",
        )
    if not 1 <= args.episodes <= 1000:
        raise ConfigError("--episodes", args.episodes, "must be in [1, 1000]", "e.g. --episodes 10")
    if args.cost_updates < 0 or (args.cost_only and args.cost_updates < 1):
        raise ConfigError(
            "--cost-updates",
            args.cost_updates,
            "must be >= 1 with --cost-only (and never negative)",
            "e.g. --cost-updates 200",
        )
    algos = comma_names("--algos", args.algos, ALGOS)
    libs = [] if args.cost_only else comma_names("--libs", args.libs, tuple(LIB_NAMES))
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        raise ConfigError(
            "--seeds", args.seeds, "must be comma-separated integers", "e.g. --seeds 0,1"
        ) from None
    int_list("--seeds", seeds, example="e.g. --seeds 0,1")
    if not Path(args.dataset).is_file():
        raise ConfigError(
            "--dataset", args.dataset, "no such file", "pass a D4RL-format .hdf5 file"
        )
    if args.env is not None:
        check_env_id("--env", args.env)
    if args.report_only and not Path(args.out).is_dir():
        raise ConfigError(
            "--out", args.out, "no such folder to report on", "pass the --out of earlier runs"
        )
    if "ours" in libs or args.cost_updates:
        for algo in algos:
            our_hparams(algo, args.task)
    if ("d3rlpy" in libs and not args.report_only) or args.cost_updates:
        try:
            import d3rlpy  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--libs",
                args.libs,
                "d3rlpy is not installed (an optional bench dependency)",
                "pip install -e .[bench] (docs/baselines.md), or pass --libs ours",
            ) from None
    return algos, libs, seeds


def run_ours(ds, algo: str, seed: int, args) -> dict:
    from torchrl.record.loggers.csv import CSVLogger

    from torchrl_maple.baselines import BaselineTrainer, OfflineConfig, make_baseline
    from torchrl_maple.envs import env_action_bounds

    hparams = our_hparams(algo, args.task)
    b = make_baseline(
        algo,
        ds.observation_dim,
        ds.action_dim,
        action_bounds=env_action_bounds(args.env),
        obs_mean=ds.stats.obs_mean,
        obs_std=ds.stats.obs_std,
        hparams=hparams,
        seed=seed,
    )
    config = OfflineConfig(
        updates=args.updates,
        eval_every=args.eval_every,
        eval_episodes=args.episodes,
        eval_seed=EVAL_SEED,
        seed=seed,
    )
    run_dir = Path(args.out) / f"ours_{algo}_{seed}"
    # each evaluation's score as it comes (OUT/ours_<algo>_<seed>/), a checkpoint after each
    logger = CSVLogger(f"ours_{algo}_{seed}", log_dir=str(args.out))
    trainer = BaselineTrainer(
        ds,
        b,
        config,
        args.env,
        logger=logger,
        progress=False,
        checkpoint_dir=run_dir / "checkpoints",
        resume=args.resume,
        run_config=_run_config(args, algo, seed, hparams),
    )
    clock = _CpuClock(run_dir / "cpu_seconds.json", args.resume)
    trainer.register_op("checkpoint", lambda: clock.save(trainer.epoch))
    summary = trainer.train()
    curve = [(p["updates"], p.get("normalized_score")) for p in summary["curve"]]
    return {"curve": curve, "cpu_seconds": clock.total(), "hparams": b.hparams}


def _run_config(args, algo: str, seed: int, hparams: dict) -> dict:
    """What a resumed run must share with the one that wrote its checkpoint."""
    return {
        "dataset": str(Path(args.dataset).resolve()),
        "algo": algo,
        "seed": seed,
        "updates": args.updates,
        "eval_every": args.eval_every,
        "episodes": args.episodes,
        "hparams": dict(hparams),
    }


class _CpuClock:
    """Training CPU seconds of one run over its invocations: a resumed run adds to what the
    earlier ones recorded at their last checkpoint (``path``, written after each one)."""

    def __init__(self, path: Path, resume: bool):
        self.path, self.t0 = path, time.process_time()
        self.before = 0.0
        if resume and path.is_file():
            self.before = float(json.loads(path.read_text())["cpu_seconds"])

    def total(self) -> float:
        return self.before + time.process_time() - self.t0

    def save(self, epoch: int) -> None:
        atomic_write_json({"cpu_seconds": self.total(), "epoch": epoch}, self.path)


def d3rlpy_config(algo: str, d3rlpy):
    """d3rlpy's algorithms with the settings of its reproduction scripts (``reproductions/
    offline/{iql,td3_plus_bc,cql}.py``; BC: CORL's lr and batch), state standardisation."""
    scaler = d3rlpy.preprocessing.StandardObservationScaler()
    if algo == "iql":
        sched = d3rlpy.optimizers.CosineAnnealingLRFactory(T_max=1_000_000)
        return d3rlpy.algos.IQLConfig(
            actor_learning_rate=3e-4,
            critic_learning_rate=3e-4,
            actor_optim_factory=d3rlpy.optimizers.AdamFactory(lr_scheduler_factory=sched),
            batch_size=256,
            weight_temp=3.0,
            max_weight=100.0,
            expectile=0.7,
            reward_scaler=d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=1000.0),
            observation_scaler=scaler,
        )
    if algo == "td3bc":
        return d3rlpy.algos.TD3PlusBCConfig(
            actor_learning_rate=3e-4,
            critic_learning_rate=3e-4,
            batch_size=256,
            target_smoothing_sigma=0.2,
            target_smoothing_clip=0.5,
            alpha=2.5,
            update_actor_interval=2,
            observation_scaler=scaler,
        )
    if algo == "cql":
        encoder = d3rlpy.models.encoders.VectorEncoderFactory([256, 256, 256])
        return d3rlpy.algos.CQLConfig(
            actor_learning_rate=1e-4,
            critic_learning_rate=3e-4,
            temp_learning_rate=1e-4,
            actor_encoder_factory=encoder,
            critic_encoder_factory=encoder,
            batch_size=256,
            n_action_samples=10,
            alpha_learning_rate=0.0,
            conservative_weight=10.0,
            observation_scaler=scaler,
        )
    if algo == "bc":
        return d3rlpy.algos.BCConfig(
            learning_rate=3e-4,
            batch_size=256,
            policy_type="deterministic",
            observation_scaler=scaler,
        )
    raise ValueError(f"no d3rlpy config for {algo!r}")


def d3rlpy_dataset(ds, d3rlpy):
    data = ds.data
    done = data[K.NEXT_DONE].reshape(-1).numpy()
    terminated = data[K.NEXT_TERMINATED].reshape(-1).numpy()
    timeouts = done & ~terminated
    timeouts[-1] = not terminated[-1]  # the file's last, unfinished episode ends there
    return d3rlpy.dataset.MDPDataset(
        observations=data[K.OBSERVATION].numpy(),
        actions=data[K.ACTION].numpy(),
        rewards=data[K.NEXT_REWARD].reshape(-1, 1).numpy(),
        terminals=terminated.astype(np.float32),
        timeouts=timeouts.astype(np.float32),
    )


def run_d3rlpy(ds, algo: str, seed: int, args) -> dict:
    """d3rlpy's fit, evaluated every ``--eval-every`` updates. After each evaluation its weights
    and optimiser states (``save_model``: torch state dicts, loaded back with torch's
    weights-only loader) and the curve so far are kept in ``OUT/d3rlpy_<algo>_<seed>/``; with
    ``--resume`` a killed run continues from there. The resumed part draws a new random stream
    (``d3rlpy.seed(seed + 1000 * evaluations done)``): d3rlpy keeps no RNG state to restore."""
    import d3rlpy

    run_dir = Path(args.out) / f"d3rlpy_{algo}_{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    progress_file = run_dir / "progress.json"
    config = _run_config(args, algo, seed, {})
    progress = {"epoch": 0, "curve": [], "cpu_seconds": 0.0, "weights": None}
    if args.resume and progress_file.is_file():
        progress = json.loads(progress_file.read_text())
        if progress.get("config") != config:
            raise ConfigError(
                "--resume",
                str(progress_file),
                "written by another run (dataset, seed, updates or evaluation differ)",
                "resume with that run's arguments or use another --out",
            )
    done = int(progress["epoch"])
    model = d3rlpy_config(algo, d3rlpy).create(device="cpu:0")
    dataset = d3rlpy_dataset(ds, d3rlpy)
    d3rlpy.seed(seed + 1000 * done)
    if done:
        from d3rlpy.algos.utility import build_scalers_with_transition_picker

        build_scalers_with_transition_picker(model, dataset)  # the same fit as fit()'s
        model.build_with_dataset(dataset)
        model.load_model(str(run_dir / progress["weights"]))

    def act(obs: torch.Tensor) -> torch.Tensor:
        flat = obs.reshape(-1, obs.shape[-1]).to(torch.float32).numpy()
        return torch.as_tensor(model.predict(flat)).reshape(*obs.shape[:-1], -1)

    policy = TensorDictModule(act, in_keys=[K.OBSERVATION], out_keys=[K.ACTION])
    curve, cpu = [tuple(p) for p in progress["curve"]], float(progress["cpu_seconds"])
    if done * args.eval_every >= args.updates:
        return {"curve": curve, "cpu_seconds": cpu}
    fitter = model.fitter(
        dataset,
        n_steps=args.updates - done * args.eval_every,
        n_steps_per_epoch=args.eval_every,
        show_progress=False,
        save_interval=10**9,
        logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
    )
    t0 = time.process_time()
    for epoch, _ in fitter:
        cpu += time.process_time() - t0
        res = evaluate(
            policy,
            gym_env_factory(args.env, num_envs=args.episodes),
            episodes=args.episodes,
            seed=EVAL_SEED,
            env_id=args.env,
        )
        curve.append(((done + epoch) * args.eval_every, res["normalized_score"]))
        _keep_d3rlpy_progress(model, run_dir, done + epoch, curve, cpu, config)
        t0 = time.process_time()
    return {"curve": curve, "cpu_seconds": cpu}


def _keep_d3rlpy_progress(model, run_dir: Path, epoch: int, curve, cpu, config: dict) -> None:
    """Weights first (a new file), then the progress naming them, then the older weights go:
    a kill at any point leaves a progress file whose weights exist and match its epoch."""
    weights = f"model_{epoch:04d}.pt"
    buffer = io.BytesIO()
    model.impl.save_model(buffer)  # what ``model.save_model(fname)`` writes
    atomic_write_bytes(buffer.getvalue(), run_dir / weights)
    progress = {
        "epoch": epoch,
        "curve": curve,
        "cpu_seconds": cpu,
        "weights": weights,
        "config": config,
    }
    atomic_write_json(progress, run_dir / "progress.json")
    for old in run_dir.glob("model_*.pt"):
        if old.name != weights:
            old.unlink()


def d3rlpy_cost(ds, algo: str, updates: int, warmup: int = 20) -> float:
    """Process-time ms of one bare d3rlpy update (its batch sampling included), one thread."""
    import d3rlpy

    d3rlpy.seed(0)
    model = d3rlpy_config(algo, d3rlpy).create(device="cpu:0")
    dataset = d3rlpy_dataset(ds, d3rlpy)
    quiet = {"show_progress": False, "save_interval": 10**9}
    nolog = d3rlpy.logging.NoopAdapterFactory()
    # fit() fits the scalers and builds the networks; its steps are the warm-up
    model.fit(dataset, n_steps=warmup, n_steps_per_epoch=warmup, logger_adapter=nolog, **quiet)
    t0 = time.process_time()
    for _ in range(updates):
        model.update(dataset.sample_transition_batch(256))
    return 1000 * (time.process_time() - t0) / updates


def cost(ds, algos, updates: int) -> dict:
    """Ours (``bench/baselines.py``'s lean path) and d3rlpy's ms per bare update, and the ratio."""
    sys.path.insert(0, str(ROOT / "bench"))
    from baselines import bench_one

    out = {}
    for algo in algos:
        ours = bench_one(algo, "lean", ds.data, updates, 20)["ms_per_update"]
        theirs = d3rlpy_cost(ds, algo, updates)
        out[algo] = {
            "ours_ms": ours,
            "d3rlpy_ms": round(theirs, 3),
            "ratio": round(ours / theirs, 3),
        }
    return out


def table(results: dict, algos, libs) -> str:
    lines = ["| algo | " + " | ".join(LIB_NAMES[lib] for lib in libs) + " |"]
    lines.append("|---" * (len(libs) + 1) + "|")
    for algo in algos:
        cells = []
        for lib in libs:
            runs = [r for r in results if r["algo"] == algo and r["lib"] == lib]
            if not runs:
                cells.append("-")
                continue
            scores = np.array([[s for _, s in r["curve"]] for r in runs], dtype=float)
            mean = " / ".join(f"{v:.1f}" for v in scores.mean(0))
            cells.append(f"{mean} ({len(runs)} seed{'s' * (len(runs) > 1)})")
        lines.append(f"| {algo} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _seed_scores(results, algo: str, lib: str) -> tuple[np.ndarray, np.ndarray]:
    """Per seed: the last evaluation's score and the mean over every evaluation."""
    runs = [r for r in results if r["algo"] == algo and r["lib"] == lib]
    curves = [np.array([s for _, s in r["curve"]], dtype=float) for r in runs]
    return np.array([c[-1] for c in curves]), np.array([c.mean() for c in curves])


def verdicts(results, algos) -> dict:
    """Ours against d3rlpy's seed spread, per algo: "within or above" when our seeds' mean is at
    least d3rlpy's lowest seed, for the last evaluation and for the mean over the curve."""
    out = {}
    for algo in algos:
        ours, theirs = _seed_scores(results, algo, "ours"), _seed_scores(results, algo, "d3rlpy")
        if not len(ours[0]) or not len(theirs[0]):
            continue
        row = {}
        for i, what in enumerate(("last", "curve_mean")):
            mine, ref = ours[i], theirs[i]
            row[what] = {
                "ours": [round(float(v), 1) for v in mine],
                "d3rlpy": [round(float(v), 1) for v in ref],
                "ours_mean": round(float(mine.mean()), 1),
                "d3rlpy_range": [round(float(ref.min()), 1), round(float(ref.max()), 1)],
                "within_or_above": bool(mine.mean() >= ref.min()),
            }
        out[algo] = row
    return out


def verdict_table(verdict: dict) -> str:
    lines = [
        "| algo | last: ours (seeds) | last: d3rlpy (seeds) | curve mean: ours "
        "| curve mean: d3rlpy | within d3rlpy's spread or above (last / curve mean) |",
        "|---|---|---|---|---|---|",
    ]
    for algo, row in verdict.items():
        last, mean = row["last"], row["curve_mean"]

        def seeds(v):
            return f"{np.mean(v):.1f} ({', '.join(f'{x:.1f}' for x in v)})"

        yes = " / ".join("yes" if r["within_or_above"] else "no" for r in (last, mean))
        lines.append(
            f"| {algo} | {seeds(last['ours'])} | {seeds(last['d3rlpy'])} | {seeds(mean['ours'])} "
            f"| {seeds(mean['d3rlpy'])} | {yes} |"
        )
    return "\n".join(lines)


def finished_runs(path: Path, updates: int) -> list[dict]:
    """The runs of an earlier invocation that trained ``updates`` updates (``--resume``)."""
    if not path.is_file():
        return []
    return [r for r in json.loads(path.read_text())["results"] if r["updates"] == updates]


RUN_RESULT = "result.json"
"""Each finished run's entry, in its own folder (``OUT/<lib>_<algo>_<seed>/result.json``)."""


def run_key(run: dict) -> tuple[str, str, int]:
    return run["algo"], run["lib"], int(run["seed"])


def collected_runs(out: Path, updates: int) -> list[dict]:
    """Every finished run of ``updates`` updates in ``out``: ``results.json``'s and each run
    folder's ``result.json`` (written as the run ends, so that two processes sharing ``--out``,
    e.g. one per library, see each other's runs); a run folder's entry wins."""
    runs = {run_key(r): r for r in finished_runs(out / "results.json", updates)}
    for path in sorted(out.glob(f"*_*_*/{RUN_RESULT}")):
        run = json.loads(path.read_text())
        if run.get("updates") == updates:
            runs[run_key(run)] = run
    return list(runs.values())


def report_libs(results: list[dict], algos, libs) -> list[str]:
    """The table's columns: the libraries asked for and any other with runs of ``algos``."""
    present = {r["lib"] for r in results if r["algo"] in algos}
    return [lib for lib in LIB_NAMES if lib in libs or lib in present]


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--task", default=None, help="e.g. hopper-medium (picks our per-task settings)")
    p.add_argument("--env", default=None, help="default: the dataset's env_id")
    p.add_argument("--algos", default="iql,td3bc,bc,cql")
    p.add_argument("--libs", default="ours,d3rlpy")
    p.add_argument("--seeds", default="0")
    p.add_argument("--updates", type=int, default=20_000)
    p.add_argument("--eval-every", type=int, default=5000)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--out", default="bench_vs_d3rlpy")
    p.add_argument("--cost-updates", type=int, default=0, help="N > 0: also time N bare updates")
    p.add_argument("--cost-only", action="store_true", help="only the --cost-updates timing")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep DIR/results.json's finished runs; continue killed ones from their last eval",
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="train nothing: the table and verdicts of the runs finished in --out",
    )
    args = p.parse_args(argv)
    try:
        return _main(args)
    except MapleError as err:  # a bad argument or file, a checkpoint of another run: one line
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def _main(args) -> dict:
    algos, libs, seeds = check_arguments(args)
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # stdout: the JSON alone
    ds = read_d4rl(args.dataset)
    args.env = args.env or ds.env_id
    check_dataset_env(ds, args.env, allow_env_mismatch=True)
    runner = {"ours": run_ours, "d3rlpy": run_d3rlpy}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mine: dict[tuple, dict] = {}  # this invocation's runs

    def results() -> list[dict]:
        earlier = collected_runs(out, args.updates) if args.resume or args.report_only else []
        return [r for r in earlier if run_key(r) not in mine] + list(mine.values())

    for algo in algos:
        for lib in [] if args.report_only else libs:
            for seed in seeds:
                if args.resume and (algo, lib, seed) in {run_key(r) for r in results()}:
                    continue  # finished here or by a process sharing --out
                res = runner[lib](ds, algo, seed, args)
                run = {"algo": algo, "lib": lib, "seed": seed, **res, "updates": args.updates}
                mine[run_key(run)] = run
                atomic_write_json(run, out / f"{lib}_{algo}_{seed}" / RUN_RESULT)
                atomic_write_json({"results": results()}, out / "results.json")
    runs = results()
    report = {"results": runs, "table": table(runs, algos, report_libs(runs, algos, libs))}
    report["verdicts"] = verdicts(runs, algos)
    if report["verdicts"]:
        report["table"] += "\n\n" + verdict_table(report["verdicts"])
    if args.cost_updates > 0:
        report["cost_ms_per_update"] = cost(ds, algos, args.cost_updates)
    atomic_write_json(report, out / "results.json")
    atomic_write_text(report["table"] + "\n", out / "table.md")
    print(json.dumps({k: v for k, v in report.items() if k != "results"}, indent=1))
    return report


if __name__ == "__main__":
    main()
