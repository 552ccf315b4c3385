"""The trainer's rollout round through a TorchRL ``Collector`` vs the direct ``env.rollout``.

Both ways in one process, alternately, on the same model env, policy and sizes (paper: 50,000
start states x H = 10, m = 20, the MAPLE GRU policy); prints one JSON object with the process CPU
time of each (the machine is shared: the wall clock measures the neighbours) and the collector's
extra CPU time as a fraction (``collector_overhead_cpu``, best of ``--repeats`` each).

    .venv/bin/python bench/collector.py [--starts 50000] [--members 20] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_maple.data import collect_dataset
from torchrl_maple.envs import imagine, make_model_env
from torchrl_maple.io import to_strict_json
from torchrl_maple.objectives import make_maple_loss
from torchrl_maple.world_model import GaussianEnsemble

DO, DA = 17, 6


def timed(fn) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    assert out.shape[-1] > 0
    return time.perf_counter() - t0, time.process_time() - c0


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--starts", type=int, default=50_000)
    p.add_argument("--members", type=int, default=20)
    p.add_argument("--horizon", type=int, default=10)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    data = collect_dataset("HalfCheetah-v5", 2000, seed=0, progress=False)
    model = GaussianEnsemble(DO, DA, num_members=args.members, stats=data.stats)
    loss = make_maple_loss(DO, DA)
    env = make_model_env(
        model, data, batch_size=args.starts, recurrent_states=loss.recurrent_states
    )
    env.set_seed(0)
    collector = Collector(
        env,
        loss.policy,
        frames_per_batch=args.starts * args.horizon,
        total_frames=-1,
        reset_at_each_iter=True,
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,
        track_traj_ids=False,
    )
    best = {"direct": (float("inf"),) * 2, "collector": (float("inf"),) * 2}
    with set_exploration_type(ExplorationType.RANDOM):
        runs = {
            "direct": lambda: imagine(env, None, loss.policy, args.horizon),
            "collector": collector.next,
        }
        for _ in range(args.repeats):
            for name, fn in runs.items():
                wall, cpu = timed(fn)
                best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    collector.shutdown()
    out = {
        "starts": args.starts,
        "horizon": args.horizon,
        "members": args.members,
        "threads": args.threads,
        "load_average_1min": os.getloadavg()[0],
        "direct_round_s": best["direct"][0],
        "direct_round_cpu_s": best["direct"][1],
        "collector_round_s": best["collector"][0],
        "collector_round_cpu_s": best["collector"][1],
        "collector_overhead_cpu": best["collector"][1] / best["direct"][1] - 1.0,
    }
    print(json.dumps(to_strict_json(out), indent=1, allow_nan=False))


if __name__ == "__main__":
    main()
