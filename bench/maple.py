"""Speed of MAPLE's two inner loops at the paper's sizes; prints one JSON object.

* ``grad_step_ms``: one sequence-SAC gradient step (actor + policy GRU, critics + value GRU,
  alpha, target update) on 256 segments of H = 10, HalfCheetah dims (17 / 6), GRU 128, z 16,
  MLPs 256 x 256; also MOPO's step (256 transitions, no GRU) for comparison;
* ``*_cpu_*``: the process CPU time of the same work (the machine is shared: wall time
  depends on the load, reported as ``load_average_1min``);
* ``rollout_round_s``: one rollout round, 50,000 start states x 10 steps through the MAPLE policy
  (GRU + actor) and an m = 20 ensemble (4 x 200, penalty over all members).

    .venv/bin/python bench/maple.py [--steps 10] [--starts 50000] [--members 20] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_maple.data import collect_dataset
from torchrl_maple.envs import imagine, make_model_env
from torchrl_maple.modules import GaussianEnsemble
from torchrl_maple.objectives import SequenceSACLoss, make_maple_loss

DO, DA = 17, 6


def make_loss(recurrent: bool) -> SequenceSACLoss:
    return make_maple_loss(DO, DA, context=recurrent)


def fake_segments(b: int, t: int) -> TensorDict:
    return TensorDict(
        {
            "observation": torch.randn(b, t, DO),
            "action": torch.rand(b, t, DA) * 2 - 1,
            "prev_action": torch.rand(b, t, DA) * 2 - 1,
            "valid": torch.ones(b, t, dtype=torch.bool),
            "policy_hidden": torch.zeros(b, 1, 128).unsqueeze(1).expand(b, t, 1, 128),
            "value_hidden": torch.zeros(b, 1, 128).unsqueeze(1).expand(b, t, 1, 128),
            "next": {
                "observation": torch.randn(b, t, DO),
                "reward": torch.randn(b, t, 1),
                "terminated": torch.zeros(b, t, 1, dtype=torch.bool),
                "done": torch.zeros(b, t, 1, dtype=torch.bool),
            },
        },
        [b, t],
    )


def time_grad_step(recurrent: bool, steps: int) -> float:
    loss = make_loss(recurrent)
    batch = fake_segments(256, 10) if recurrent else fake_segments(256, 1)
    params = [p for g in loss.parameter_groups().values() for p in g]
    opt = torch.optim.Adam(params, lr=3e-4)
    updater = loss.make_target_updater(5e-3)

    def step():
        out = loss(batch)
        opt.zero_grad(set_to_none=True)
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        opt.step()
        updater.step()

    for _ in range(2):
        step()
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        step()
    return (1000 * (time.perf_counter() - t0) / steps, 1000 * (time.process_time() - c0) / steps)


def time_rollout(starts: int, members: int, horizon: int = 10) -> dict:
    data = collect_dataset("HalfCheetah-v5", 2000, seed=0, progress=False)
    model = GaussianEnsemble(DO, DA, num_members=members, stats=data.stats)
    loss = make_loss(True)
    env = make_model_env(model, data, batch_size=starts, recurrent_states=loss.recurrent_states)
    warm = make_model_env(model, data, batch_size=1000, recurrent_states=loss.recurrent_states)
    policy = loss.policy
    env.set_seed(0)
    with set_exploration_type(ExplorationType.RANDOM):
        imagine(warm, None, policy, horizon)  # warm-up
        t0, c0 = time.perf_counter(), time.process_time()
        traj = imagine(env, None, policy, horizon)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert traj.shape == (starts, horizon)
    return {
        "rollout_round_s": seconds,
        "rollout_round_cpu_s": cpu,
        "rollout_model_steps_per_s": starts * horizon / seconds,
        "starts": starts,
        "horizon": horizon,
        "members": members,
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--starts", type=int, default=50_000)
    p.add_argument("--members", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    maple_ms, maple_cpu_ms = time_grad_step(True, args.steps)
    mopo_ms, mopo_cpu_ms = time_grad_step(False, args.steps)
    out = {
        "machine": platform.processor() or platform.machine(),
        "threads": args.threads,
        "torch": torch.__version__,
        "load_average_1min": os.getloadavg()[0],
        "grad_step_ms": maple_ms,
        "grad_step_cpu_ms": maple_cpu_ms,
        "grad_step_segments": 256,
        "grad_step_horizon": 10,
        "mopo_grad_step_ms": mopo_ms,
        "mopo_grad_step_cpu_ms": mopo_cpu_ms,
        **time_rollout(args.starts, args.members),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
