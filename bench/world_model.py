"""Benchmark of the dynamics ensemble: training and imagined-rollout throughput (prints JSON).

For E = 7, 20, 200 members (4 x 200 SiLU, HalfCheetah dims 17 + 6 -> 1 + 17): training
samples/s (member-transitions per second through forward + backward + Adam) and GFLOP/s; the
imagined rollout of N start states x H steps through ``EnsembleModelEnv`` + ``imagine`` (penalty
over all members, uniform random actions) in model-steps/s and GFLOP/s; and the same rollout
through a plain per-member Python loop (``nn.Linear`` layers), written here as the reference.
``matmul_gflops`` is this machine's dense float32 matmul rate (2048 x 2048), the ceiling: the
median of measurements at the start and after each ensemble (all in ``matmul_gflops_samples``).

    python bench/world_model.py                  # N = 50,000, H = 10 (E = 200: 5,000 x 2, scaled)
    python bench/world_model.py --threads 2 --clock wall

The default, one thread timed by its CPU time (``--clock cpu``), measures this code rather than
the neighbours on a shared machine; every rate, the matmul ceiling included, uses the same clock.
The per-member loop runs N / 5 rows for 2 steps (E = 200: the same rows), rates scale by rows.

Both precisions run in the same process: ``ensembles`` (and the loop reference) is the float32
path, ``fast`` the default ``precision="bf16"`` path (products in bfloat16, see docs/speed.md),
``speedup`` the ratio of the two rates per E; ``bf16_matmul_gflops`` is the bfloat16 ceiling.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from tensordict import TensorDict
from torch.nn import functional as F

from torchrl_maple.data import DatasetStats
from torchrl_maple.envs import EnsembleModelEnv, imagine
from torchrl_maple.io import to_strict_json
from torchrl_maple.precision import DEFAULT_PRECISION, autocast
from torchrl_maple.world_model import GaussianEnsemble
from torchrl_maple.world_model.gaussian import auto_chunk_size
from torchrl_maple.world_model.loss import DynamicsLoss
from torchrl_maple.world_model.training import make_adam

OBS, ACT = 17, 6


CLOCK = {"wall": time.perf_counter, "cpu": time.process_time}
_clock = time.perf_counter


def _best_time(fn, repeats: int) -> float:
    fn()  # warm up
    times = []
    for _ in range(repeats):
        t0 = _clock()
        fn()
        times.append(_clock() - t0)
    return min(times)


def matmul_gflops(size: int = 2048, repeats: int = 5, dtype=torch.float32) -> float:
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    return 2 * size**3 / _best_time(lambda: a @ b, repeats) / 1e9


def _stats() -> DatasetStats:
    z, o = torch.zeros, torch.ones
    return DatasetStats(z(OBS), o(OBS), z(ACT), o(ACT), -o(OBS), o(OBS), -1.0, 1.0, 1, 1, 0, 0, 0)


def bench_train(
    model: GaussianEnsemble, steps: int, batch: int = 256, precision: str = "fp32"
) -> dict:
    e = model.num_members
    td = TensorDict(
        {
            "observation": torch.randn(e, batch, OBS),
            "action": torch.randn(e, batch, ACT),
            "next": {"observation": torch.randn(e, batch, OBS), "reward": torch.randn(e, batch, 1)},
        },
        [e, batch],
    )
    loss_fn = DynamicsLoss(model)
    optim = make_adam(model.parameters(), 1e-3)

    def run():
        for _ in range(steps):
            with autocast(precision):
                out = loss_fn(td)
            loss = out["loss_nll"] + out["loss_logvar_bounds"] + out["loss_weight_decay"]
            optim.zero_grad()
            loss.backward()
            optim.step()

    dt = _best_time(run, 2) / steps
    rows = e * batch
    return {
        "train_samples_per_s": rows / dt,
        "train_gflops": 3 * model.flops_per_row() / e * rows / dt / 1e9,
    }


def bench_rollout(
    model: GaussianEnsemble, n: int, horizon: int, chunk: int, precision: str = "fp32"
) -> dict:
    env = EnsembleModelEnv(
        model, stats=_stats(), termination="none", chunk_size=chunk, precision=precision
    )
    start = TensorDict(
        {"observation": torch.randn(n, OBS), "prev_action": torch.zeros(n, ACT)}, [n]
    )
    dt = _best_time(lambda: imagine(env, start, None, horizon), 1)
    rate = n * horizon / dt
    return {
        "rollout_steps_per_s": rate,
        "rollout_gflops": rate * model.flops_per_row() / 1e9,
        "rollout_rows": n,
        "rollout_horizon": horizon,
    }


@torch.no_grad()
def loop_rollout(model: GaussianEnsemble, n: int, horizon: int) -> float:
    """The reference: every member as its own MLP of ``F.linear`` layers, one after another."""
    layers = [
        (lin.weight.transpose(1, 2).contiguous(), lin.bias.squeeze(1))
        for lin in model.trunk.linear_layers
    ]
    obs, od = torch.randn(n, OBS), model.out_dim
    member = model.elites[torch.randint(model.num_elites, (n,))]
    rows = torch.arange(n)

    def run():
        state = obs
        for _ in range(horizon):
            act = torch.rand(n, ACT) * 2 - 1
            x = model.normalize_inputs(state, act)
            means, norms, logvars = [], [], []
            for e in range(model.num_members):
                h = x
                for i, (w, b) in enumerate(layers):
                    h = F.linear(h, w[e], b[e])
                    h = F.silu(h) if i < len(layers) - 1 else h
                mean, lv = h[:, :od], model.bound_logvar(h[:, od:].unsqueeze(0))[0]
                means.append(mean)
                logvars.append(lv)
                norms.append(lv.exp().sum(-1).sqrt())
            mean, lv = torch.stack(means)[member, rows], torch.stack(logvars)[member, rows]
            penalty = torch.stack(norms).amax(0)
            sample = mean + (0.5 * lv).exp() * torch.randn_like(mean)
            state = (state + sample[:, 1:]).clamp(-100, 100)
        return penalty

    return n * horizon / _best_time(run, 1)


def _fast_entry(model, big: bool, n: int, h: int, chunk: int | None) -> dict:
    """The default-precision path on the same model and sizes (``chunk``: that path's own)."""
    fast = bench_train(model, steps=2 if big else 5, precision=DEFAULT_PRECISION)
    fast["chunk"] = chunk  # None: the model's auto chunk for this precision
    roll = bench_rollout(model, n, h, chunk, precision=DEFAULT_PRECISION)
    fast.update({k: v for k, v in roll.items() if k.startswith("rollout_steps")})
    fast["rollout_gflops"] = roll["rollout_gflops"]
    return fast


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument(
        "--clock",
        choices=sorted(CLOCK),
        default="cpu",
        help="cpu: process CPU time (only meaningful with --threads 1); wall",
    )
    parser.add_argument("--rows", type=int, default=50_000, help="start states for E = 7 and 20")
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--rows-200", type=int, default=5_000, help="start states for E = 200")
    parser.add_argument("--horizon-200", type=int, default=2)
    parser.add_argument("--chunk", type=int, default=None, help="rows per chunk (default: auto)")
    parser.add_argument("--members", type=int, nargs="+", default=[7, 20, 200])
    args = parser.parse_args()
    global _clock
    _clock = CLOCK[args.clock]
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    result = {
        "matmul_gflops": matmul_gflops(),
        "bf16_matmul_gflops": matmul_gflops(dtype=torch.bfloat16),
        "threads": torch.get_num_threads(),
        "clock": args.clock,
        "chunk": args.chunk,
        "ensembles": {},
        "fast": {},
        "speedup": {},
        "fast_precision": DEFAULT_PRECISION,
    }
    for e in args.members:
        model = GaussianEnsemble(OBS, ACT, num_members=e)
        big = e >= 100
        n, h = (args.rows_200, args.horizon_200) if big else (args.rows, args.horizon)
        entry = bench_train(model, steps=2 if big else 5)
        entry["chunk"] = auto_chunk_size(min(e, 20)) if args.chunk is None else args.chunk
        entry.update(bench_rollout(model, n, h, entry["chunk"]))
        fast = _fast_entry(model, big, n, h, args.chunk)
        result["fast"][str(e)] = fast
        result["speedup"][str(e)] = {
            "train": fast["train_samples_per_s"] / entry["train_samples_per_s"],
            "rollout": fast["rollout_steps_per_s"] / entry["rollout_steps_per_s"],
        }
        n_loop, h_loop = (n, h) if big else (max(n // 5, 1), 2)
        entry["loop_rollout_steps_per_s"] = loop_rollout(model, n_loop, h_loop)
        entry["rollout_vs_loop"] = entry["rollout_steps_per_s"] / entry["loop_rollout_steps_per_s"]
        entry["matmul_gflops_here"] = matmul_gflops()  # the ceiling again, right after
        entry["rollout_fraction_of_matmul"] = entry["rollout_gflops"] / result["matmul_gflops"]
        result["ensembles"][str(e)] = entry
    ens = result["ensembles"]
    if "20" in ens and "200" in ens:
        result["cost_200_over_20"] = (
            ens["20"]["rollout_steps_per_s"] / ens["200"]["rollout_steps_per_s"]
        )
    samples = [result["matmul_gflops"]] + [v["matmul_gflops_here"] for v in ens.values()]
    result["matmul_gflops_samples"] = samples
    result["matmul_gflops"] = sorted(samples)[len(samples) // 2]  # the median: the ceiling
    for v in ens.values():
        v["rollout_fraction_of_matmul"] = v["rollout_gflops"] / result["matmul_gflops"]
    print(json.dumps(to_strict_json(result), indent=1, allow_nan=False))


if __name__ == "__main__":
    main()
