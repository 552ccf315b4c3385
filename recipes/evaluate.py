"""Deploy saved policies in the real env, original or with changed dynamics (paper Sec. 6.4).

    python recipes/evaluate.py run_dir=DIR [env_id=...] [perturb=gravity:0.5] [episodes=10] [seed=0]
    python recipes/evaluate.py run_dir=DIR perturb=[mass:1.5,friction:0.5]
    python recipes/evaluate.py suite=table5 runs=[DIR1,DIR2] [out=outputs/table5]
    python recipes/evaluate.py suite=table5 runs=[DIR3] merge=OLD/table5.json out=OLD

One evaluation writes ``DIR/eval/<name>.json`` (``return``, ``return_std``,
``normalized_score``, ``episodes``, ``perturb``, ``env_id``, per-episode returns). The Table 5
suite evaluates every run on its env family's cases (Walker2d density, HalfCheetah gravity,
Hopper friction, x0.5 and x1.5) and writes ``table5.md`` (ours beside the paper's numbers) and
``table5.json`` into ``out``; with ``merge=``, the rows of an earlier ``table5.json`` are kept
for the runs not given again (their run directories need not exist any more).
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.cli import check_evaluate, check_policy_env, load_run, recipe
from torchrl_maple.deploy.evaluate import evaluate_deployed
from torchrl_maple.deploy.table5 import merge_rows, read_table5, run_table5, table5_markdown
from torchrl_maple.envs.perturb import parse_perturbation, perturbation_name
from torchrl_maple.io import atomic_write_json

log = logging.getLogger(__name__)


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


def evaluate_one(cfg: DictConfig) -> dict:
    perturb = parse_perturbation(_plain(cfg.perturb))  # checked before loading anything
    policy = load_run(cfg.run_dir)
    env_id = check_policy_env(policy, cfg.env_id)  # sizes fit, before any episode
    result = evaluate_deployed(
        policy,
        env_id,
        perturb=perturb,
        episodes=int(cfg.episodes),
        seed=int(cfg.seed),
        max_steps=cfg.max_steps,
        deterministic=bool(cfg.deterministic),
    )
    result["checkpoint"] = policy.source
    name = cfg.name or f"{result['env_id'].replace('/', '_')}_{perturbation_name(perturb)}"
    path = Path(policy.run_dir) / "eval" / f"{name}.json"
    atomic_write_json(result, path, indent=2)
    log.info(
        "%s in %s (%s): return %.1f +- %.1f, normalized %s -> %s",  # score None: no D4RL ref
        result["algo"],
        result["env_id"],
        result["perturb_name"],
        result["return"],
        result["return_std"],
        "n/a" if result["normalized_score"] is None else f"{result['normalized_score']:.2f}",
        path,
    )
    return result


def evaluate_suite(cfg: DictConfig) -> dict:
    runs = list(_plain(cfg.runs) or [cfg.run_dir])  # check_evaluate: known suite, runs exist
    rows = run_table5(
        runs,
        episodes=int(cfg.episodes),
        seed=int(cfg.seed),
        original=bool(cfg.original),
        max_steps=cfg.max_steps,
        progress=bool(cfg.progress),
    )
    if cfg.merge:  # checked by check_evaluate: a table5.json with the same episodes
        rows = merge_rows(read_table5(cfg.merge)["rows"], rows)
    out = Path(cfg.out)
    table = table5_markdown(rows)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table5.md").write_text(table)
    atomic_write_json({"rows": rows, "episodes": cfg.episodes}, out / "table5.json")
    log.info("Table 5 -> %s\n%s", out / "table5.md", table)
    return {"rows": rows}


@recipe("evaluate")
def main(cfg: DictConfig) -> dict:
    check_evaluate(cfg)  # run dirs, perturbation, counts: before any policy is loaded
    torch.set_num_threads(int(cfg.threads))
    return evaluate_suite(cfg) if cfg.suite else evaluate_one(cfg)


if __name__ == "__main__":
    main()
