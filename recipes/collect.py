"""Collect D4RL-format datasets from the shipped SAC behaviour snapshots (stochastic actions).

One dataset (``env``, ``quality``, ``size``, ``out``) or, with ``suite=mujoco``, all fifteen
(Hopper-v5, HalfCheetah-v5, Walker2d-v5 x random, medium, expert, medium-expert, medium-replay)
into ``out_dir``. Writes ``summary.json`` (behaviour return, normalized score, steps/s per
dataset) and the same as a markdown table, ``datasets.md``, into hydra's output directory.
``protocol=d4rl`` (default) spreads ``medium-replay`` over training time like D4RL's replay
buffer; ``protocol=equal-replay`` gives the equal-share mix of the datasets made before.

    python recipes/collect.py env=Hopper-v5 quality=medium size=200000 out=hopper-medium-v5.hdf5
    python recipes/collect.py suite=mujoco size=200000 out_dir=datasets
    python recipes/collect.py env=Hopper-v5 quality=medium format=minari  # a Minari dataset
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from tqdm import tqdm

from torchrl_maple.behavior.datasets import QUALITIES, check_collect_request, collect_quality
from torchrl_maple.behavior.manifest import SNAPSHOT_DIR
from torchrl_maple.behavior.report import datasets_table
from torchrl_maple.cli import make_logger, recipe
from torchrl_maple.configs.recipes import CollectConfig
from torchrl_maple.data import env_family, normalized_score
from torchrl_maple.data.minari_io import check_minari_id, minari_root, write_minari
from torchrl_maple.errors import ConfigError, UnknownNameError
from torchrl_maple.io import atomic_write_json


def dataset_name(env_id: str, quality: str) -> str:
    """D4RL's naming with this project's version: ``hopper-medium-replay-v5.hdf5``."""
    return f"{env_family(env_id)}-{quality}-v5.hdf5"


def minari_id(env_id: str, quality: str) -> str:
    """The Minari id of a dataset (``format=minari``): ``torchrl_maple/hopper/medium-v0``."""
    return f"torchrl_maple/{env_family(env_id)}/{quality}-v0"


def _minari_root(cfg: DictConfig) -> Path:
    """``format=minari``: ``out_dir``, else ``MINARI_DATASETS_PATH`` (or Minari's default)."""
    return Path(cfg.out_dir) if cfg.out_dir is not None else minari_root()


def _minari_jobs(cfg: DictConfig) -> list[tuple[str, str, Path]]:
    """``format=minari``: each job's dataset folder ``<root>/<id>`` (``out``: the one id)."""
    if cfg.suite == "mujoco":
        ids = [(e, q, minari_id(e, q)) for e in cfg.suite_envs for q in QUALITIES]
    else:
        name = cfg.out if cfg.out is not None else minari_id(cfg.env, cfg.quality)
        ids = [(cfg.env, cfg.quality, check_minari_id(name, "out"))]
    return [(e, q, _minari_root(cfg) / i) for e, q, i in ids]


def _collect(env_id: str, quality: str, cfg: DictConfig, path: Path, progress: bool) -> dict:
    root = Path(cfg.snapshot_root) if cfg.snapshot_root is not None else SNAPSHOT_DIR
    ds = collect_quality(
        env_id,
        quality,
        int(cfg.size),
        seed=int(cfg.seed),
        path=None if cfg.get("format") == "minari" else path,
        root=root,
        progress=progress,
        protocol=str(cfg.protocol),
    )
    if cfg.get("format") == "minari":  # a local Minari dataset at <root>/<id>
        folder = _minari_root(cfg)
        dataset_id = path.relative_to(folder).as_posix()
        write_minari(ds, dataset_id, root=folder, overwrite=bool(cfg.overwrite))
    meta = ds.metadata
    ret = meta["behavior_return_mean"]
    score = None
    if ret is not None and env_family(env_id) in ("hopper", "halfcheetah", "walker2d"):
        score = float(normalized_score(ret, env_id))  # D4RL x100 scale already
    return {
        "env": env_id,
        "quality": quality,
        "protocol": meta["protocol"],
        "path": str(path),
        "size": meta["size"],
        "return_mean": ret,
        "return_std": meta["behavior_return_std"],
        "episodes": meta["behavior_episodes"],
        "normalized_score": score,
        "steps_per_s": meta["steps_per_s"],
        "snapshots": list(meta["snapshots"]),
        "medium_target_reached": meta["medium_target_reached"],
    }


def _log_results(logger, results: list[dict]) -> None:
    """One logger step per dataset: behaviour return, normalized score and steps/s."""
    for step, r in enumerate(results):
        for key in ("return_mean", "normalized_score", "steps_per_s"):
            if r[key] is not None:
                logger.log_scalar(f"{r['env']}/{r['quality']}/{key}", float(r[key]), step=step)


def plan_jobs(cfg: DictConfig, out: Path) -> list[tuple[str, str, Path]]:
    """``(env, quality, file)`` of every dataset to collect, each checked before any is
    collected: a known env with snapshots, a known quality, a large enough size, and a file
    that does not exist yet (``overwrite=true`` replaces it)."""
    if cfg.suite not in (None, "mujoco"):
        raise UnknownNameError("suite", cfg.suite, "unknown", "use suite=mujoco or leave it null")
    root = Path(cfg.snapshot_root) if cfg.snapshot_root is not None else SNAPSHOT_DIR
    if cfg.get("format", "d4rl") not in ("d4rl", "minari"):
        fix = "use format=d4rl (an .hdf5 file) or format=minari (a local Minari dataset)"
        raise UnknownNameError("format", cfg.format, "unknown", fix)
    if cfg.get("format") == "minari":
        jobs = _minari_jobs(cfg)
    elif cfg.suite == "mujoco":
        folder = Path(cfg.out_dir) if cfg.out_dir is not None else out / "datasets"
        jobs = [(e, q, folder / dataset_name(e, q)) for e in cfg.suite_envs for q in QUALITIES]
    else:
        path = Path(cfg.out) if cfg.out is not None else out / dataset_name(cfg.env, cfg.quality)
        jobs = [(cfg.env, cfg.quality, path)]
    for env_id, quality, path in jobs:
        check_collect_request(str(env_id), str(quality), cfg.size, root, cfg.protocol)
        if path.exists() and not cfg.overwrite:
            raise ConfigError(
                "out" if cfg.suite is None else "out_dir",
                str(path),
                "the file exists and collecting would overwrite it",
                "choose another name, or pass overwrite=true to replace it",
            )
    return jobs


@recipe("collect")
def main(cfg: DictConfig) -> dict:
    CollectConfig.from_config(cfg)  # size, seed, switches (plan_jobs checks the envs and qualities)
    torch.set_num_threads(int(cfg.threads))
    out = Path(HydraConfig.get().runtime.output_dir)
    jobs = plan_jobs(cfg, out)
    t0 = time.perf_counter()
    if cfg.suite == "mujoco":
        results = []
        bar = tqdm(jobs, desc="suite mujoco", unit="dataset")
        for env_id, quality, path in bar:
            bar.set_postfix_str(f"{env_id} {quality}")
            results.append(_collect(env_id, quality, cfg, path, progress=False))
    else:
        env_id, quality, path = jobs[0]
        results = [_collect(env_id, quality, cfg, path, progress=True)]
    elapsed = time.perf_counter() - t0
    total = sum(r["size"] for r in results)
    summary = {
        "datasets": results,
        "seed": int(cfg.seed),
        "time_s": round(elapsed, 1),
        "steps_per_s": round(total / elapsed, 1),
    }
    atomic_write_json(summary, out / "summary.json")
    _log_results(make_logger(cfg.logger, str(out), "collect"), results)
    table = datasets_table(results)
    (out / "datasets.md").write_text(table)
    print(table)
    return summary


if __name__ == "__main__":
    main()
