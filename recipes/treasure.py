"""Treasure Explorer (paper Sec. 5, Figs. 5, 6 and 15): adaptable vs conservative policy.

Trains the adaptable policy (GRU context extractor + MLP, PPO, worlds drawn uniformly per episode)
and the conservative policy (MLP, PPO with a large penalty for entering the unknown room),
evaluates both and the tabular optimal / probe-reduce references in each world, and writes
``summary.json`` and three plots into hydra's output directory.

    python recipes/treasure.py
    python recipes/treasure.py env.ghost_reward=-1 adaptable.iterations=60
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from torchrl_maple.cli import make_logger, recipe
from torchrl_maple.configs.recipes import TreasureConfig
from torchrl_maple.envs.treasure import WORLDS, TreasureExplorerEnv
from torchrl_maple.envs.treasure_policies import reference_returns, tabular_policy
from torchrl_maple.io import atomic_write_json
from torchrl_maple.trainers.treasure_ppo import (
    PPOConfig,
    evaluate,
    make_adaptable_agent,
    make_conservative_agent,
    train_ppo,
)

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

POLICIES = ("optimal", "probe_reduce", "adaptable", "conservative")
COLORS = {"optimal": "k", "probe_reduce": "tab:orange", "adaptable": "tab:blue",
          "conservative": "tab:green"}  # fmt: skip


def _average(per_world: dict[str, float], probs) -> float:
    weights = [1.0] * len(WORLDS) if probs is None else [float(p) for p in probs]
    return sum(w * per_world[k] for w, k in zip(weights, WORLDS)) / sum(weights)


def _train(name, cfg, env_kwargs, logger, pbar):
    """Builds, trains and evaluates one PPO agent; returns (evaluation, learning curve)."""
    sub = OmegaConf.to_container(cfg[name], resolve=True)
    iterations = sub.pop("iterations")
    penalty = sub.pop("unknown_penalty", 0.0)
    agent = make_adaptable_agent(**sub) if name == "adaptable" else make_conservative_agent(**sub)
    ppo = PPOConfig(**cfg.ppo, iterations=iterations, unknown_penalty=penalty)
    env = TreasureExplorerEnv(
        ppo.num_envs, seed=cfg.seed, world_probs=cfg.world_probs, **env_kwargs
    )

    def deploy(world):
        return agent.wrap_env(TreasureExplorerEnv(cfg.eval.num_envs, world=world, **env_kwargs))

    curve = {"iteration": [], "train": [], "eval_iteration": [], "eval": []}

    def callback(it, metrics):
        curve["iteration"].append(it + 1)
        curve["train"].append(metrics["return"])
        for key, value in metrics.items():
            logger.log_scalar(f"{name}/{key}", value, step=it + 1)
        if (it + 1) % cfg.eval.every == 0 or it + 1 == iterations:
            per_world = {w: r["return"] for w, r in evaluate(agent.policy(), deploy).items()}
            curve["eval_iteration"].append(it + 1)
            curve["eval"].append(_average(per_world, cfg.world_probs))
            logger.log_scalar(f"{name}/eval_return", curve["eval"][-1], step=it + 1)
        pbar.set_postfix({name: f"{metrics['return']:.2f}"})
        pbar.update(1)

    train_ppo(agent, env, ppo, callback=callback)
    return evaluate(agent.policy(), deploy), curve


def plot_learning_curves(curves, refs, path):
    """Fig. 5: training return (sampled actions) and deterministic evaluation per iteration."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, curve in curves.items():
        ax.plot(curve["iteration"], curve["train"], color=COLORS[name], alpha=0.35, lw=1)
        ax.plot(curve["eval_iteration"], curve["eval"], color=COLORS[name], lw=2,
                label=f"{name} (deterministic)")  # fmt: skip
    for kind in ("optimal", "probe_reduce"):
        ax.axhline(refs["average"][kind], color=COLORS[kind], ls="--", label=f"{kind} (theory)")
    ax.set(xlabel="PPO iteration", ylabel="average return over worlds",
           title="Treasure Explorer: learning curves (faint: training batches)")  # fmt: skip
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_cumulative(results, path):
    """Fig. 6: the up-to-now cumulative reward at each step, in each world."""
    fig, axes = plt.subplots(1, len(WORLDS), figsize=(12, 3.6), sharex=True)
    for ax, world in zip(axes, WORLDS):
        for i, name in enumerate(POLICIES):
            cum = results[name][world]["cumulative"]
            ax.plot(range(1, len(cum) + 1), cum, marker="o", color=COLORS[name], label=name,
                    ls="-" if name in ("adaptable", "conservative") else "--",
                    markersize=7 - 1.5 * i)  # fmt: skip
        ax.set(title=world, xlabel="step", ylabel="up-to-now cumulative reward")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_actions(results, path):
    """Fig. 15: the action taken at each step, per policy and world (colour: P(up))."""
    rows = ("conservative", "optimal", "adaptable", "probe_reduce")
    fig, axes = plt.subplots(1, len(WORLDS), figsize=(12, 3.2))
    for ax, world in zip(axes, WORLDS):
        grid = torch.tensor([results[name][world]["up"] for name in rows])
        ax.imshow(grid, cmap="coolwarm", vmin=0, vmax=1, aspect="auto")
        for (r, c), p in zip(torch.cartesian_prod(*map(torch.arange, grid.shape)).tolist(),
                             grid.flatten().tolist()):  # fmt: skip
            ax.text(c, r, "up" if p >= 0.5 else "right", ha="center", va="center", fontsize=9)
        ax.set_xticks(range(grid.shape[1]), [str(i + 1) for i in range(grid.shape[1])])
        ax.set_yticks(range(len(rows)), rows if world == WORLDS[0] else [""] * len(rows))
        ax.set(title=world, xlabel="step")
    fig.suptitle("Actions per step (red: up / probe, blue: right / apple)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@recipe("treasure")
def main(cfg: DictConfig) -> dict:
    TreasureConfig.from_config(cfg)  # seed, world probabilities, every section's numbers
    start = time.time()
    out = Path(HydraConfig.get().runtime.output_dir)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    env_kwargs = OmegaConf.to_container(cfg.env, resolve=True)
    refs = reference_returns(**env_kwargs, world_probs=cfg.world_probs)
    logger = make_logger(cfg.logger, str(out), "treasure")
    results, curves = {}, {}
    total = cfg.adaptable.iterations + cfg.conservative.iterations
    with tqdm(total=total, desc="treasure PPO") as pbar:
        for name in ("adaptable", "conservative"):
            results[name], curves[name] = _train(name, cfg, env_kwargs, logger, pbar)
    for kind in ("optimal", "probe_reduce"):
        results[kind] = evaluate(
            tabular_policy(kind),
            lambda w: TreasureExplorerEnv(cfg.eval.num_envs, world=w, **env_kwargs),
        )
    worlds = {w: {name: results[name][w]["return"] for name in POLICIES} for w in WORLDS}
    average = {
        name: _average({w: worlds[w][name] for w in WORLDS}, cfg.world_probs) for name in POLICIES
    }
    summary = {
        "worlds": worlds,
        "average": average,
        "reference": refs,
        "behaviour": {w: {n: results[n][w]["up"] for n in POLICIES} for w in WORLDS},
        "wall_time_s": time.time() - start,
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    plot_learning_curves(curves, refs, out / "learning_curves.png")
    plot_cumulative(results, out / "cumulative_reward.png")
    plot_actions(results, out / "actions.png")
    atomic_write_json(summary, out / "summary.json")
    return summary


if __name__ == "__main__":
    main()
