"""Deploy saved policies in the real env, original or with changed dynamics (paper Sec. 6.4).

    python recipes/evaluate.py run_dir=DIR [env_id=...] [perturb=gravity:0.5] [episodes=10] [seed=0]
    python recipes/evaluate.py run_dir=DIR perturb=[mass:1.5,friction:0.5]
    python recipes/evaluate.py suite=table5 runs=[DIR1,DIR2] [out=outputs/table5]
    python recipes/evaluate.py suite=table5 runs=[DIR3] merge=OLD/table5.json out=OLD

One evaluation writes ``DIR/eval/<name>.json`` (or ``out=FILE``) (``return``, ``return_std``,
``normalized_score``, ``episodes``, ``perturb``, ``env_id``, per-episode returns). The Table 5
suite evaluates every run on its env family's cases (Walker2d density, HalfCheetah gravity,
Hopper friction, x0.5 and x1.5) and writes ``table5.md`` (ours beside the paper's numbers) and
``table5.json`` into ``out``; with ``merge=``, the rows of an earlier ``table5.json`` are kept
for the runs not given again (their run directories need not exist any more). Output files
are checked before any evaluation: an existing one is refused unless ``overwrite=true`` (the
suite's ``out`` may hold the ``table5.json`` given as ``merge=``), a folder where a file goes
is refused, and every file is written atomically.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.cli import recipe
from torchrl_maple.configs.recipes import EvaluateConfig
from torchrl_maple.deploy.evaluate import evaluate_deployed
from torchrl_maple.deploy.runs import check_merged_table, check_policy_env, check_run_dir, load_run
from torchrl_maple.deploy.table5 import (
    merge_rows,
    read_table5,
    run_table5,
    table5_markdown,
    table_protocol,
)
from torchrl_maple.envs.perturb import parse_perturbation, perturbation_name
from torchrl_maple.errors import ConfigError
from torchrl_maple.io import atomic_write_json, atomic_write_text, check_output_file

SUITE_OUT = "outputs/table5"

log = logging.getLogger(__name__)


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


def evaluate_one(cfg: DictConfig) -> dict:
    perturb = parse_perturbation(_plain(cfg.perturb))  # checked before loading anything
    if cfg.out:  # an explicit output file: checked before the policy is loaded
        check_output_file(cfg.out, "out", overwrite=cfg.overwrite)
    policy = load_run(cfg.run_dir)
    env_id = check_policy_env(policy, cfg.env_id)  # sizes fit, before any episode
    name = cfg.name or f"{env_id.replace('/', '_')}_{perturbation_name(perturb)}"
    default = Path(policy.run_dir) / "eval" / f"{name}.json"
    path = check_output_file(cfg.out or default, "out", overwrite=bool(cfg.overwrite))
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


def check_suite_outputs(cfg: DictConfig) -> Path:
    """The suite's folder ``out`` (default ``outputs/table5``), checked before any evaluation:
    not a file, and its ``table5.md`` / ``table5.json`` new, or ``overwrite=true``, or the
    ``table5.json`` named by ``merge=`` (the documented way to grow a table in place)."""
    out = Path(str(cfg.out or SUITE_OUT))
    if out.exists() and not out.is_dir():
        raise ConfigError(
            "out",
            str(out),
            "is a file; suite=table5 writes table5.md and table5.json into a folder",
            "pass out=FOLDER (made if missing)",
        )
    merged = Path(str(cfg.merge)).resolve() if cfg.merge else None
    for name in ("table5.md", "table5.json"):
        target = out / name
        replaced = bool(cfg.overwrite) or (
            merged is not None and (out / "table5.json").resolve() == merged
        )
        check_output_file(target, "out", overwrite=replaced)
    return out


def evaluate_suite(cfg: DictConfig) -> dict:
    out = check_suite_outputs(cfg)  # before any evaluation
    runs = list(_plain(cfg.runs) or [cfg.run_dir])  # check_evaluate: known suite, runs exist
    rows = run_table5(
        runs,
        episodes=int(cfg.episodes),
        seed=int(cfg.seed),
        original=bool(cfg.original),
        max_steps=cfg.max_steps,
        deterministic=bool(cfg.deterministic),
        progress=bool(cfg.progress),
    )
    if cfg.merge:  # checked by check_evaluate: a table5.json of the same protocol
        mix = bool(cfg.get("mix_protocols", False))
        rows = merge_rows(read_table5(cfg.merge)["rows"], rows, mix_protocols=mix)
    table = table5_markdown(rows)
    atomic_write_text(table, out / "table5.md")
    record = {"rows": rows, "episodes": cfg.episodes, "protocol": table_protocol(rows)}
    atomic_write_json(record, out / "table5.json")
    log.info("Table 5 -> %s\n%s", out / "table5.md", table)
    return {"rows": rows}


def check_evaluate(cfg: DictConfig) -> EvaluateConfig:
    """The settings (:class:`~torchrl_maple.configs.recipes.EvaluateConfig`), then the runs:
    each a directory with a policy checkpoint, and the table to merge into (same protocol)."""
    settings = EvaluateConfig.from_config(cfg)
    if settings.suite:
        for i, run in enumerate(settings.run_list()):
            check_run_dir(f"runs[{i}]", run, checkpoint=True)
        check_merged_table("merge", cfg.get("merge"), OmegaConf.to_container(cfg, resolve=True))
    else:
        check_run_dir("run_dir", settings.run_dir, checkpoint=True)
    return settings


@recipe("evaluate")
def main(cfg: DictConfig) -> dict:
    check_evaluate(cfg)  # run dirs, perturbation, counts: before any policy is loaded
    if not isinstance(cfg.overwrite, bool):
        raise ConfigError("overwrite", cfg.overwrite, "must be true or false", "overwrite=true")
    if cfg.suite:
        check_suite_outputs(cfg)
    torch.set_num_threads(int(cfg.threads))
    return evaluate_suite(cfg) if cfg.suite else evaluate_one(cfg)


if __name__ == "__main__":
    main()
