"""Train a behaviour policy with SAC online, the way D4RL made its MuJoCo datasets.

Evaluates (stochastic actions) and saves an actor snapshot every ``sac.eval_every`` steps,
checkpoints atomically every ``sac.checkpoint_every`` steps and resumes from ``run_dir``;
``publish=true`` copies the random / replay / medium / expert snapshots into the package and
updates its manifest. Writes ``summary.json``, ``learning_curve.png`` and CSV logs into hydra's
output directory.

    python recipes/behavior.py env=Hopper-v5 run_dir=behavior_runs/Hopper-v5 publish=true
    python recipes/behavior.py env=Hopper-v5 run_dir=behavior_runs/Hopper-v5 train=false \
        publish=true      # publish the snapshots of a run (even one still training)
    python recipes/behavior.py env=Pendulum-v1 sac.total_steps=4000 sac.init_random_steps=500 \
        sac.hidden=[64,64] sac.lr=1e-3 sac.eval_every=500 medium_target=-600
"""

from __future__ import annotations

from pathlib import Path

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.behavior import SACConfig, SACTrainer
from torchrl_maple.behavior.manifest import (
    MEDIUM_TARGETS,
    SNAPSHOT_DIR,
    load_run_evals,
    publish_run,
)
from torchrl_maple.behavior.report import plot_learning_curves
from torchrl_maple.cli import make_logger, recipe
from torchrl_maple.configs.recipes import BehaviorRunConfig
from torchrl_maple.data import resolve_gym_id
from torchrl_maple.deploy.runs import check_run_dir
from torchrl_maple.errors import ConfigError, UnknownNameError
from torchrl_maple.io import atomic_write_json


def _medium_target(cfg: DictConfig) -> float | None:
    if cfg.medium_target is not None:
        return float(cfg.medium_target)
    return MEDIUM_TARGETS.get(cfg.env)


def _result_from_run_dir(run_dir: Path) -> dict:
    """The training result of an earlier (or still running) run, from its ``evals.json``."""
    evals = load_run_evals(run_dir)["evals"]
    return {
        "step": evals[-1]["step"],
        "evals": evals,
        "resumed_from": None,
        "best": max(evals, key=lambda e: e["return_mean"]),
        "train_time_s": evals[-1]["train_time_s"],
    }


@recipe("behavior")
def main(cfg: DictConfig) -> dict:
    settings = BehaviorRunConfig.from_config(cfg)  # seed, the sac section, switches: first
    if not cfg.get("train", True):  # only summarise: the run must be there
        check_run_dir("run_dir", settings.run_dir)
    torch.set_num_threads(int(cfg.threads))
    out = Path(HydraConfig.get().runtime.output_dir)
    run_dir = Path(cfg.run_dir) if cfg.run_dir is not None else out / "run"
    if resolve_gym_id(str(cfg.env)) != cfg.env:
        fix = f"env={resolve_gym_id(cfg.env)}"
        raise UnknownNameError("env", cfg.env, "not a gymnasium id", fix)
    target = _medium_target(cfg)
    if cfg.publish and target is None:
        raise ConfigError(
            "medium_target",
            None,
            f"publish=true needs a medium target for {cfg.env}",
            "set medium_target=<return>",
        )
    sac = SACConfig(
        **OmegaConf.to_container(cfg.sac, resolve=True),
        seed=int(cfg.seed),
        target_return=target,
        steps_after_target=cfg.steps_after_target,
    )
    logger = make_logger(cfg.logger, str(out), f"behavior_{cfg.env}")

    def log_fn(metrics: dict, step: int) -> None:
        for key, value in metrics.items():
            logger.log_scalar(key, value, step=step)

    if cfg.train:
        result = SACTrainer(cfg.env, sac, run_dir, log_fn=log_fn).train(resume=bool(cfg.resume))
    else:
        result = _result_from_run_dir(run_dir)
    best = result["best"]
    summary = {
        "env": cfg.env,
        "seed": int(cfg.seed),
        "steps": result["step"],
        "resumed_from": result["resumed_from"],
        "train_time_s": round(result["train_time_s"], 1),
        "steps_per_s": round(result["step"] / max(result["train_time_s"], 1e-9), 1),
        "best_return_mean": best["return_mean"],
        "best_return_std": best["return_std"],
        "best_step": best["step"],
        "medium_target": target,
        "medium_target_reached": target is not None
        and any(e["return_mean"] >= target for e in result["evals"]),
        "run_dir": str(run_dir),
        "evals": result["evals"],
    }
    if cfg.publish:
        root = Path(cfg.publish_root) if cfg.publish_root is not None else SNAPSHOT_DIR
        summary["published"] = publish_run(
            run_dir, target=target, n_replay=int(cfg.n_replay), root=root
        )
    atomic_write_json(summary, out / "summary.json")
    targets = {cfg.env: target} if target is not None else None
    plot_learning_curves({cfg.env: result["evals"]}, out / "learning_curve.png", targets=targets)
    return summary


if __name__ == "__main__":
    main()
