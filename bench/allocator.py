"""Ensemble training steps with glibc's default allocation policy and with ``keep_freed_memory``.

The policy is per process, so each measurement is a fresh child process; the two policies
alternate (``default``, ``keep``, ``default``, ...) so that a shared machine's load falls on both
alike, and the ratio of their medians is the speedup (prints JSON). Each child trains an
ensemble of E members (4 x 200 SiLU, HalfCheetah dims) for a few steps of 256 rows per member,
timed by process CPU time (page faults are system time, so they count), one thread; with
``--threads 2 --clock wall`` as the recipes run on a quiet 2-core machine.

    python bench/allocator.py                     # E = 20 and 200, fp32, 3 rounds
    python bench/allocator.py --members 200 --rounds 5 --threads 2 --clock wall
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

POLICIES = ("default", "keep")


def child(members: list[int], steps: int, precision: str, threads: int, clock: str) -> dict:
    """One process: set the policy from the environment, then time training steps per E."""
    import torch

    sys.path.insert(0, os.path.dirname(__file__))
    import world_model as bench  # bench/world_model.py

    from torchrl_maple.allocator import keep_freed_memory
    from torchrl_maple.precision import resolve_precision
    from torchrl_maple.world_model import GaussianEnsemble

    torch.set_num_threads(threads)
    active = keep_freed_memory()
    bench._clock = time.process_time if clock == "cpu" else time.perf_counter
    out = {"keep_freed_memory": active, "precision": resolve_precision(precision)}
    for e in members:
        torch.manual_seed(0)
        model = GaussianEnsemble(bench.OBS, bench.ACT, num_members=e)
        rate = bench.bench_train(model, steps, precision=out["precision"])
        out[str(e)] = rate["train_samples_per_s"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, nargs="+", default=[20, 200])
    parser.add_argument("--steps", type=int, default=4, help="training steps per timing")
    parser.add_argument("--rounds", type=int, default=3, help="processes per policy")
    parser.add_argument("--precision", default="fp32", choices=("auto", "fp32", "bf16"))
    parser.add_argument("--threads", type=int, default=1, help="torch threads per child")
    parser.add_argument("--clock", default="cpu", choices=("cpu", "wall"))
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.members, args.steps, args.precision, args.threads, args.clock)))
        return
    runs = {p: [] for p in POLICIES}
    for _ in range(args.rounds):
        for policy in POLICIES:
            env = dict(os.environ, TORCHRL_MAPLE_MALLOC=policy, OMP_NUM_THREADS=str(args.threads))
            cmd = [sys.executable, __file__, "--child", "--steps", str(args.steps)]
            cmd += ["--threads", str(args.threads), "--clock", args.clock]
            cmd += ["--precision", args.precision, "--members", *map(str, args.members)]
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            runs[policy].append(json.loads(done.stdout.strip().splitlines()[-1]))
    result = {"precision": runs["keep"][0]["precision"], "rounds": args.rounds}
    result.update(threads=args.threads, clock=args.clock, members={})
    for e in map(str, args.members):
        rates = {p: statistics.median(r[e] for r in runs[p]) for p in POLICIES}
        result["members"][e] = {
            "train_samples_per_s_default": round(rates["default"]),
            "train_samples_per_s_keep": round(rates["keep"]),
            "speedup": round(rates["keep"] / rates["default"], 3),
        }
    result["keep_was_set"] = all(r["keep_freed_memory"] for r in runs["keep"])
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
