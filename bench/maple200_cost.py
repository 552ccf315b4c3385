"""Cost per epoch of MAPLE-200 relative to MAPLE-20 (paper Sec. 6.3.2: "10 times longer").

Runs ``recipes/maple.py`` once per algo, back to back on the same data and machine, with the
same reduced epoch (the paper's ratio of 50 start states per SAC step: ``--starts`` start
states, ``--starts / 50`` SAC steps). Each child process times its phases with
``time.process_time`` (``time.perf_counter`` is replaced before the recipe runs), so the
summary's phase seconds are CPU seconds of its one thread. On a shared machine that is the
stable measure: wall time mostly measures the neighbours. Prints one JSON object.

    python bench/maple200_cost.py [--starts 2500] [--epochs 2] [--data FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import runpy
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from torchrl_maple.io import to_strict_json

ROOT = Path(__file__).resolve().parents[1]


def child(argv: list[str]) -> None:
    time.perf_counter = time.process_time  # phase seconds = this process's CPU seconds
    sys.argv = [str(ROOT / "recipes" / "maple.py"), *argv]
    runpy.run_path(sys.argv[0], run_name="__main__")


def run(algo: str, args, out: Path) -> dict:
    steps = max(1, args.starts // 50)
    overrides = [
        f"algo={algo}",
        f"dataset.path={args.data}",
        "dataset.generate_env=HalfCheetah-v5",
        "dataset.generate_size=10000",
        "world_model.max_epochs=1",
        f"trainer.rollout_batch_size={args.starts}",
        f"trainer.model_pool_size={5 * args.starts}",
        f"trainer.steps_per_epoch={steps}",
        f"trainer.epochs={args.epochs}",
        f"trainer.eval_every={args.epochs + 1}",
        "trainer.eval_episodes=1",
        "trainer.eval_max_steps=10",
        f"trainer.checkpoint_every={args.epochs + 1}",
        "progress=false",
        f"hydra.run.dir={out / algo}",
    ]
    cmd = [sys.executable, __file__, "--child", *overrides]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{algo} failed:\n{proc.stderr[-3000:]}")
    summary = json.loads((out / algo / "summary.json").read_text())
    sec, epochs = summary["seconds"], summary["epochs"]
    per_epoch = {k: sec[k] / epochs for k in ("model_rollouts", "sac_updates", "hidden_refresh")}
    per_epoch["total"] = sum(per_epoch.values())
    return {"horizon": summary["config"]["horizon"], "epochs": epochs, "cpu_s_per_epoch": per_epoch}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        return child(sys.argv[2:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--starts", type=int, default=2500)
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--data", default=None, help="a HalfCheetah-v5 hdf5 (made if missing)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        args.data = args.data or str(Path(tmp) / "hc_random_10k.hdf5")
        results = {algo: run(algo, args, Path(tmp)) for algo in ("maple", "maple200")}
    a, b = (results[k]["cpu_s_per_epoch"] for k in ("maple", "maple200"))
    results["ratio_maple200_over_maple20"] = {k: b[k] / a[k] for k in a if a[k] > 0}
    results["settings"] = {"starts": args.starts, "sac_steps": max(1, args.starts // 50)}
    print(json.dumps(to_strict_json(results), indent=1, allow_nan=False))


if __name__ == "__main__":
    main()
