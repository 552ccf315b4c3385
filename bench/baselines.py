"""CPU cost of one update of each model-free baseline, split into its phases (one thread).

    python bench/baselines.py [--updates 200] [--warmup 20] [--algos iql,cql,td3bc,bc]
                              [--paths reference,lean] [--dataset FILE.hdf5] [--profile]

Prints ONE JSON object: per algo and path, the process-time ms per update and its split into
``sampling`` (the replay buffer's batch), ``forward`` (the grouped TorchRL loss), ``backward``,
``optimizer`` (Adam, zero_grad, and the reference path's global gradient norm) and ``target``
(the soft update, on the steps it is due). Paths:

* ``reference``: the earlier update -- every loss term at every step (TD3+BC's actor loss also on
  the steps it is not applied, detached) and TorchRL's ``DefaultOptimizationStepper``, which
  computes the global gradient norm and synchronises on it (``float``) every update; CQL's
  conservative term is TorchRL's ``CQLLoss`` estimator (``conservative_estimator=torchrl``);
* ``lean``: what ``BaselineTrainer`` runs now -- ``GroupedLoss(lazy=True)`` computes a delayed
  group only when it is applied, and no gradient norm is taken; TD3+BC steps its critic, then
  its actor against the updated critic (``SequentialOptimizationStepper``, the reference's order:
  two backward passes and two Adam calls on the actor's steps); CQL's conservative term is the
  paper's CQL(H) estimator (``CQLHLoss``).

Without ``--dataset`` the batches come from a synthetic Hopper-sized buffer (200,000
transitions, observation 11, action 3): the cost of an update does not depend on the values.
``--profile`` adds the forward pass's ten most expensive operators (torch.profiler, self CPU).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

import torch
from tensordict import TensorDict

from torchrl_maple import keys as K
from torchrl_maple.algorithms import MODEL_FREE, algorithm_names
from torchrl_maple.baselines import make_baseline
from torchrl_maple.baselines.trainer import BATCH_KEYS, GroupedLoss, summed_losses
from torchrl_maple.data import make_transition_buffer
from torchrl_maple.errors import MapleError
from torchrl_maple.ranges import comma_names

PHASES = ("sampling", "forward", "backward", "optimizer", "target")


def synthetic_data(n: int = 200_000, obs_dim: int = 11, act_dim: int = 3) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            K.OBSERVATION: torch.randn(n, obs_dim, generator=g),
            K.ACTION: torch.rand(n, act_dim, generator=g) * 2 - 1,
            "next": {
                "observation": torch.randn(n, obs_dim, generator=g),
                "reward": torch.randn(n, 1, generator=g),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )


def _grad_norm(optimizer) -> float:
    """TorchRL's ``DefaultOptimizationStepper`` norm (no clipping), with its ``float`` sync."""
    params = [p for g in optimizer.param_groups for p in g["params"] if p.grad is not None]
    return float(sum(p.grad.pow(2).sum() for p in params).sqrt())


def _timed_step(opt, split: dict, clock, compute, *args, grad_norm: bool = False) -> None:
    """``compute(*args)`` gives the losses, their ``loss_*`` entries summed; backward; Adam.
    Each phase's process time is added to ``split`` (a sequential update: once per group)."""
    t0 = clock()
    loss = summed_losses(compute(*args))
    t1 = clock()
    loss.backward()
    t2 = clock()
    if grad_norm:
        _grad_norm(opt)
    opt.step()
    opt.zero_grad()
    t3 = clock()
    for phase, dt in zip(("forward", "backward", "optimizer"), (t1 - t0, t2 - t1, t3 - t2)):
        split[phase] = split.get(phase, 0.0) + dt


PATHS = ("reference", "lean")
"""The update before the lean path (``reference``) and the one ``BaselineTrainer`` runs."""


def bench_one(name: str, path: str, data: TensorDict, updates: int, warmup: int) -> dict:
    obs_dim, act_dim = data[K.OBSERVATION].shape[-1], data[K.ACTION].shape[-1]
    ref = path == "reference"
    hparams = {"conservative_estimator": "torchrl"} if ref and name == "cql" else None
    b = make_baseline(name, obs_dim, act_dim, seed=0, vmap=ref, lean=not ref, hparams=hparams)
    grouped = GroupedLoss(b, lazy=path == "lean")
    opt = torch.optim.Adam([{"params": g.params, "lr": g.lr} for g in b.groups.values()])
    buffer = make_transition_buffer(data.select(*BATCH_KEYS), 256)
    spent = dict.fromkeys(PHASES, 0.0)
    clock = time.process_time
    for step in range(1, warmup + updates + 1):
        timed = step > warmup
        t0 = clock()
        batch = buffer.sample()
        t1 = clock()
        grouped.step = step
        split = {"sampling": t1 - t0}
        if path == "lean" and b.step_order:  # SequentialOptimizationStepper's order
            for group in (n for n in b.step_order if grouped.due(n)):
                _timed_step(opt, split, clock, grouped.forward_group, group, batch)
        else:
            _timed_step(opt, split, clock, grouped, batch, grad_norm=path == "reference")
        t4 = clock()
        if b.target_updater is not None and step % b.target_every == 0:
            b.target_updater.step()
        split["target"] = clock() - t4
        if timed:
            for phase, dt in split.items():
                spent[phase] += dt
    split = {k: round(1000 * v / updates, 3) for k, v in spent.items()}
    return {"ms_per_update": round(sum(split.values()), 3), **split}


def profile_forward(name: str, data: TensorDict, steps: int = 20) -> list[dict]:
    from torch.profiler import ProfilerActivity, profile

    obs_dim, act_dim = data[K.OBSERVATION].shape[-1], data[K.ACTION].shape[-1]
    b = make_baseline(name, obs_dim, act_dim, seed=0)
    grouped = GroupedLoss(b)
    buffer = make_transition_buffer(data.select(*BATCH_KEYS), 256)
    batches = [buffer.sample() for _ in range(steps)]
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for i, batch in enumerate(batches, 1):
            grouped.step = i
            grouped(batch)
    rows = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    return [
        {"op": e.key, "self_ms_per_step": round(e.self_cpu_time_total / 1000 / steps, 3)}
        for e in rows[:10]
    ]


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--algos", default="iql,cql,td3bc,bc")
    parser.add_argument("--paths", default="reference,lean")
    parser.add_argument("--dataset", default=None)
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args(argv)
    if args.updates < 1 or args.warmup < 0:
        print("error: --updates must be >= 1 and --warmup >= 0", file=sys.stderr)
        raise SystemExit(2)
    try:
        algos = comma_names("--algos", args.algos, algorithm_names(MODEL_FREE))
        paths = comma_names("--paths", args.paths, PATHS)
        if args.dataset:
            from torchrl_maple.data import read_d4rl

            data = read_d4rl(args.dataset).data
        else:
            data = synthetic_data()
    except MapleError as err:  # a bad name or dataset: one line, before any update
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # stdout: the JSON alone
    out = {"threads": torch.get_num_threads(), "updates": args.updates, "results": {}}
    for name in algos:
        res = {p: bench_one(name, p, data, args.updates, args.warmup) for p in paths}
        if "reference" in res and "lean" in res:
            res["lean_over_reference"] = round(
                res["lean"]["ms_per_update"] / res["reference"]["ms_per_update"], 3
            )
        if args.profile:
            res["forward_profile"] = profile_forward(name, data)
        out["results"][name] = res
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
