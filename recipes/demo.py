"""The main job at reduced scale (``make demo``): MAPLE and MOPO learn Pendulum-v1 from a medium
dataset, then are deployed in worlds whose dynamics changed.

1. a 20,000-step Pendulum-v1 medium dataset from the package's shipped behaviour snapshot
   (uniform-random actions only if no snapshot is shipped);
2. one 7-member dynamics ensemble trained on it (shared by both algorithms here);
3. MAPLE (GRU context, H = 10, lambda = 0.25, clip 40) and MOPO (no context, per-task H and
   lambda) with the recipe's config (``recipes/config/maple.yaml``, composed by hydra with the
   demo's reduced sizes: fewer starts, pool, batch, epochs, evaluation episodes); with 2+ cores
   MOPO trains in a second process while MAPLE trains here (``parallel=false``: one after the
   other);
4. a table of return and normalized score (last and best), ``learning_curves.png``;
5. each final policy deployed in the original world and the changed ones (Pendulum: the rod's
   mass x 1.5, harder, and x 0.5, easier; a MuJoCo env: its paper Table 5 cases), a table and
   ``summary.json``'s ``adaptation``; all under ``outputs/demo/`` (``out=``).

Pendulum because MAPLE converges on it within the demo's minutes (near the expert's return after
~2,500 updates; docs/results/claims_cpu), where on the MuJoCo locomotion tasks the demo's budget
only shows both algorithms leaving standing still (docs/results/demo). A hydra recipe
(``recipes/config/demo.yaml``; ``--cfg job`` shows every setting, ``--help`` the keys):

    .venv/bin/python recipes/demo.py                                  # ~5-10 min on 2 cores
    .venv/bin/python recipes/demo.py epochs=4 steps=50 size=10000     # a quicker look
    .venv/bin/python recipes/demo.py env=Hopper-v5 epochs=24 eval_every=2 wm_epochs=60

The paper's scale is ``python recipes/maple.py dataset.path=FILE`` (defaults = the paper).
"""

from __future__ import annotations

import multiprocessing
import os
import time
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.allocator import keep_freed_memory
from torchrl_maple.cli import (
    dataset_quality,
    make_logger,
    make_trainer,
    make_world_model,
    recipe,
    task_name,
)
from torchrl_maple.configs.run import check_bool, check_precision_setting, check_seed
from torchrl_maple.console import tqdm_logging
from torchrl_maple.data import collect_dataset, read_d4rl
from torchrl_maple.data.checks import check_dataset_size, check_env_id
from torchrl_maple.errors import ConfigError
from torchrl_maple.evaluation import safe_normalized_score
from torchrl_maple.io import atomic_write_json
from torchrl_maple.ranges import is_finite_number, positive_int

CONFIG_DIR = str(Path(__file__).resolve().parent / "config")
COUNTS = ("batch_size", "size", "members", "epochs", "steps", "eval_episodes", "eval_every")
ALGOS = ("maple", "mopo")


def check_demo(cfg: DictConfig) -> None:
    """The demo's settings before any collection: counts ``>= 1``, the seed ``>= 0``, the
    algorithms, a known env, an output folder and a dataset size that leaves the world model a
    holdout."""
    for key in (*COUNTS, "threads"):
        positive_int(key, cfg.get(key))
    positive_int("wm_epochs", cfg.get("wm_epochs"))
    episodes = cfg.get("adapt_episodes")
    if not isinstance(episodes, int) or isinstance(episodes, bool) or not 0 <= episodes <= 1000:
        raise ConfigError(
            "adapt_episodes",
            episodes,
            "must be an integer in [0, 1000] (0: skip)",
            "adapt_episodes=10",
        )
    seconds = cfg.get("wm_seconds")
    if not is_finite_number(seconds) or seconds <= 0:
        raise ConfigError("wm_seconds", seconds, "must be a number > 0", "wm_seconds=900")
    check_seed("seed", cfg.get("seed"))
    check_precision_setting("precision", cfg.get("precision"))
    if cfg.get("parallel") is not None:
        check_bool("parallel", cfg.parallel)
    algos = cfg.get("algos")
    if not OmegaConf.is_list(algos) or not algos or any(a not in ALGOS for a in algos):
        shown = OmegaConf.to_container(algos) if OmegaConf.is_config(algos) else algos
        raise ConfigError(
            "algos", shown, f"must be a non-empty list of {list(ALGOS)}", "algos=[maple,mopo]"
        )
    out = cfg.get("out")
    if not isinstance(out, str) or not out or Path(out).is_file():
        raise ConfigError("out", out, "must be a folder for the demo's files", "out=outputs/demo")
    check_dataset_size(cfg.size, path="size")  # a holdout and training data
    check_env_id("env", cfg.get("env"), optional=False)


def _parallel(cfg: DictConfig) -> bool:
    """``parallel`` as set, else (null) when the machine has 2+ cores."""
    return bool(cfg.parallel) if cfg.parallel is not None else (os.cpu_count() or 1) >= 2


def make_demo_dataset(env_id: str, path: Path, size: int, seed: int):
    """The shipped medium snapshot's data when available, else uniform-random actions."""
    if path.exists():
        return read_d4rl(path)
    try:
        from torchrl_maple.behavior.datasets import collect_quality

        return collect_quality(env_id, "medium", size=size, seed=seed, path=path)
    except (ImportError, FileNotFoundError, KeyError, ValueError) as err:
        print(f"[demo] no shipped medium snapshot ({type(err).__name__}): random data")
    collect_dataset(env_id, size, seed=seed, path=path, behavior="random")
    return read_d4rl(path)


def compose(overrides: list[str]) -> DictConfig:
    """``recipes/config/maple.yaml`` composed by hydra with ``overrides``: the MAPLE recipe's
    own config (its ``algo``, ``task`` and trainer groups) at the demo's sizes."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():  # inside the demo's hydra app
        return hydra_compose(config_name="maple", overrides=overrides)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base=None):
        return hydra_compose(config_name="maple", overrides=overrides)


def algo_config(algo: str, cfg: DictConfig, dataset, progress: bool) -> DictConfig:
    """The MAPLE recipe's config of ``algo`` at the demo's sizes (the task from the dataset:
    per-task H and lambda)."""
    pool = 5 * 2_000  # five rounds of 2,000 starts
    return compose(
        [
            f"algo={algo}",
            f"task={task_name(cfg.env, dataset_quality(dataset)) or 'null'}",  # per-task H, lambda
            f"seed={cfg.seed}",
            f"precision={cfg.precision}",
            f"progress={str(progress).lower()}",
            "trainer.rollout_batch_size=2000",
            f"trainer.model_pool_size={pool}",
            f"trainer.batch_size={cfg.batch_size if algo == 'maple' else 256}",
            f"trainer.steps_per_epoch={cfg.steps}",
            f"trainer.epochs={cfg.epochs}",
            f"trainer.eval_every={cfg.eval_every}",
            f"trainer.eval_episodes={cfg.eval_episodes}",
            "trainer.checkpoint_every=5",
        ]
    )


def run_algo(run_cfg: DictConfig, env_id: str, dataset, model, out: Path) -> dict:
    """Train ``run_cfg.algo`` on ``dataset`` with the shared world model ``model``."""
    algo = run_cfg.algo.name
    run_dir = out / algo
    logger = make_logger(run_cfg.logger, str(run_dir), algo)
    trainer = make_trainer(
        run_cfg,
        dataset,
        model,
        env_id,
        str(run_dir),
        logger=logger,
        world_model_path=out / "world_model.pt",
    )
    summary = trainer.train()
    summary["H"] = trainer.config.horizon
    summary["lambda"] = trainer.model_env.penalty_coef
    return summary


def _run_in_child(run_cfg, env_id, threads, dataset_path: str, model, out: str, queue) -> None:
    """A second process's run (``threads`` torch threads, no progress bar): its summary or its
    error."""
    torch.set_num_threads(threads)
    keep_freed_memory()
    algo = run_cfg.algo.name
    try:
        with tqdm_logging(quiet_torchrl=True):
            summary = run_algo(run_cfg, env_id, read_d4rl(dataset_path), model, Path(out))
        queue.put((algo, summary, None))
    except BaseException as err:  # reported by the parent
        queue.put((algo, None, f"{type(err).__name__}: {err}"))


def run_algos(cfg: DictConfig, dataset, model, out: Path, dataset_path: Path) -> dict:
    """Every algorithm of ``cfg.algos``; with ``parallel``, the non-MAPLE ones (MOPO) in a
    second process while MAPLE trains here with its progress bar (2 cores: twice the updates)."""
    algos = list(cfg.algos)
    side = [a for a in algos if a != "maple"] if _parallel(cfg) and "maple" in algos else []
    configs = {a: algo_config(a, cfg, dataset, progress=a not in side) for a in algos}
    ctx = multiprocessing.get_context("spawn")
    queue, children = ctx.Queue(), []
    for algo in side:
        print(f"[demo] {algo.upper()} trains in a second process (log: {out / algo / 'logs'})")
        child = ctx.Process(
            target=_run_in_child,
            args=(
                configs[algo],
                cfg.env,
                int(cfg.threads),
                str(dataset_path),
                model,
                str(out),
                queue,
            ),
            daemon=True,
        )
        child.start()
        children.append(child)
    summaries = {
        a: run_algo(configs[a], cfg.env, dataset, model, out) for a in algos if a not in side
    }
    for _ in children:
        algo, summary, error = queue.get()
        if error is not None:
            raise RuntimeError(f"the {algo.upper()} process failed: {error}")
        summaries[algo] = summary
        print(f"[demo] {algo.upper()} done: last score {summary['last_normalized_score']:.2f}")
    for child in children:
        child.join()
    return {a: summaries[a] for a in algos}


def plot(summaries: dict, behaviour_score: float | None, path: Path, env_id: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for algo, s in summaries.items():
        curve = s.get("curve", [])
        ax.plot(
            [c["epoch"] for c in curve],
            [c["normalized_score"] for c in curve],
            "o-",
            label=algo.upper(),
        )
    if behaviour_score is not None:
        ax.axhline(behaviour_score, color="grey", ls="--", label="behaviour (data)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("D4RL normalized score")
    ax.set_title(f"{env_id}, reduced scale")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@recipe("demo")
def main(cfg: DictConfig) -> dict:
    check_demo(cfg)  # counts >= 1, a known env: before any collection
    torch.set_num_threads(int(cfg.threads))
    keep_freed_memory()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    name = f"{cfg.env.split('-')[0].lower()}-demo-{cfg.size}.hdf5"
    dataset = make_demo_dataset(cfg.env, out / name, cfg.size, cfg.seed)
    wm_cfg = compose(
        [
            f"precision={cfg.precision}",
            f"world_model.num_members={cfg.members}",
            f"world_model.num_elites={max(1, int(cfg.members / 7 * 5))}",
            f"world_model.max_epochs={cfg.wm_epochs}",
            f"world_model.max_seconds={cfg.wm_seconds}",
        ]
    ).world_model
    model, report = make_world_model(wm_cfg, dataset, out, seed=cfg.seed)
    print(
        f"[demo] world model: {cfg.members} members, holdout MSE (elites) "
        f"{report.get('holdout_mse_elites', float('nan')):.4f}, {report.get('epochs')} epochs"
    )
    summaries = run_algos(cfg, dataset, model, out, out / name)
    behaviour = dataset.stats.return_mean
    behaviour_score = safe_normalized_score(behaviour, cfg.env)
    plot(summaries, behaviour_score, out / "learning_curves.png", cfg.env)
    rows = [("behaviour data", behaviour, behaviour_score, behaviour, behaviour_score, "-", "-")]
    rows += [
        (
            a.upper(),
            s["last_return"],
            s["last_normalized_score"],
            s["best_return"],
            s["best_normalized_score"],
            s["H"],
            s["lambda"],
        )
        for a, s in summaries.items()
    ]
    print(
        f"\n{cfg.env}: {len(dataset)} transitions ({dataset.metadata.get('behavior_policy')}), "
        f"{cfg.epochs} epochs x {cfg.steps} steps, {cfg.eval_episodes} eval episodes"
    )
    print("| algo | last return | last score | best return | best score | H | lambda |")
    print("|---|---|---|---|---|---|---|")
    for name, lr, ls, br, bs, h, lam in rows:
        print(f"| {name} | {lr:.1f} | {ls:.2f} | {br:.1f} | {bs:.2f} | {h} | {lam} |")
    adaptation = adapt(cfg, out)
    total = time.perf_counter() - t0
    print(f"\nlearning curves: {out / 'learning_curves.png'}; total {total:.0f} s")
    result = {
        "summaries": summaries,
        "behaviour_return": behaviour,
        "seconds": total,
        "world_model": {k: v for k, v in report.items() if k != "history"},
        "adaptation": adaptation,
    }
    atomic_write_json(result, out / "demo_summary.json")
    summary = demo_summary(summaries, behaviour_score, total, cfg, adaptation)
    atomic_write_json(summary, out / "summary.json")
    return result


def changed_worlds(env_id: str) -> dict[str, str]:
    """The worlds the demo deploys in beside the original: the claims suite's harder / easier
    worlds (``CLAIMS_CPU_WORLDS``), else the env's paper Table 5 cases, else none."""
    from torchrl_maple.deploy.table5 import cases_for
    from torchrl_maple.envs.perturb import CLAIMS_CPU_WORLDS

    if env_id in CLAIMS_CPU_WORLDS:
        return dict(CLAIMS_CPU_WORLDS[env_id])
    return {
        f"{field} x {factor:g}": f"{field}:{factor:g}" for _, field, factor in cases_for(env_id)
    }


def adapt(cfg: DictConfig, out: Path) -> dict:
    """Each trained policy deployed in the original and the changed worlds (paper Sec. 6: the
    adaptable policy reads the history and acts for the world it is in): ``adapt_episodes``
    deterministic episodes each, seeded ``10000 + i``; ``{algo: {world: normalized score}}``."""
    from torchrl_maple.deploy import load_policy
    from torchrl_maple.deploy.evaluate import evaluate_deployed

    if cfg.adapt_episodes == 0:
        return {}
    worlds = {"original": None, **changed_worlds(cfg.env)}
    scores = {}
    for algo in cfg.algos:
        policy = load_policy(out / algo)
        scores[algo] = {}
        for world, spec in worlds.items():
            res = evaluate_deployed(policy, perturb=spec, episodes=cfg.adapt_episodes, seed=10000)
            scores[algo][world] = res["normalized_score"]
    print(f"\ndeployed in changed worlds ({cfg.adapt_episodes} episodes each; normalized score):")
    print("| algo | " + " | ".join(f"{w} ({worlds[w] or 'as trained'})" for w in worlds) + " |")
    print("|---|" + "---|" * len(worlds))
    for algo, row in scores.items():
        cells = " | ".join("-" if v is None else f"{v:.1f}" for v in row.values())
        print(f"| {algo.upper()} | {cells} |")
    return scores


def demo_summary(
    summaries: dict, behaviour_score, seconds: float, cfg, adaptation: dict | None = None
) -> dict:
    """``summary.json``: the behaviour's normalized score, each algorithm's last and best
    deployed normalized score, and the run's seconds (strict JSON: no NaN)."""
    out = {"behavior_normalized_score": behaviour_score, "env": cfg.env}
    for algo, s in summaries.items():
        out[algo] = {
            "last_normalized_score": s.get("last_normalized_score"),
            "best_normalized_score": s.get("best_normalized_score"),
            "last_return": s.get("last_return"),
            "best_return": s.get("best_return"),
        }
    out.update(seconds=seconds, precision=cfg.precision, epochs=cfg.epochs, steps=cfg.steps)
    if adaptation:
        out["adaptation"] = {"episodes": cfg.adapt_episodes, "scores": adaptation}
    return out


if __name__ == "__main__":
    main()  # the recipe routes log lines through tqdm (no torchrl INFO line breaks a bar)
