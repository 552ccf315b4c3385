"""Speed of MAPLE's two inner loops at the paper's sizes, float32 vs the fast path; one JSON object.

* ``grad_step``: one sequence-SAC gradient step (actor + policy GRU, critics + value GRU, alpha,
  target update) on 256 segments of H = 10, HalfCheetah dims (17 / 6), GRU 128, z 16, MLPs
  256 x 256; also MOPO's step (256 transitions, no GRU) for comparison;
* ``rollout_round``: 50,000 start states x 10 steps through the MAPLE policy (GRU + actor) and an
  m = 20 ensemble (4 x 200, penalty over all members).

Both run twice in the same process, alternately: ``"fp32"`` is the reference (float32, the
critics vmapped by TorchRL and torch's default Adam, as before), ``"fast"`` the default
(``precision="bf16"``, the two critics as one batched network, the trainer's fused Adam). Times
are the process CPU time on one thread (the machine is shared; the wall clock measures the
neighbours), the best of ``--repeats`` alternations.
``precision_error`` runs the same start states, members, weights and noise through both
precisions. ``epoch_estimate_s`` = 1000 updates + one round (MAPLE-200: m = 200, H = 20, its
round measured on ``--starts-200`` starts and scaled to 50,000).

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
from torchrl_maple.io import to_strict_json
from torchrl_maple.objectives import make_maple_loss
from torchrl_maple.precision import DEFAULT_PRECISION
from torchrl_maple.world_model import GaussianEnsemble
from torchrl_maple.world_model.training import make_adam

DO, DA = 17, 6
FAST = DEFAULT_PRECISION


def make_loss(recurrent: bool, precision: str = FAST, reference: bool = False):
    """The loss of one path; ``reference``: TorchRL's vmapped critics (the pre-speed code)."""
    torch.manual_seed(0)
    loss = make_maple_loss(DO, DA, context=recurrent, precision=precision)
    if reference:
        loss.sac._make_vmap()
    return loss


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


def grad_stepper(loss, fused: bool = True):
    """One update as the trainer runs it: ``fused`` Adam (``make_adam``, the trainer's optimizer;
    ``False``: torch's default foreach Adam, the optimizer of the pre-speed code)."""
    params = [p for g in loss.parameter_groups().values() for p in g]
    opt = make_adam(params, 3e-4) if fused else torch.optim.Adam(params, lr=3e-4)
    updater = loss.make_target_updater(5e-3)

    def step(batch):
        out = loss(batch)
        opt.zero_grad(set_to_none=True)
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        opt.step()
        updater.step()

    return step


def time_steps(step, batch, steps: int) -> tuple[float, float]:
    """(wall ms, CPU ms) per step after two warm-up steps."""
    for _ in range(2):
        step(batch)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        step(batch)
    return 1000 * (time.perf_counter() - t0) / steps, 1000 * (time.process_time() - c0) / steps


def summed_loss(loss, batch) -> float:
    torch.manual_seed(1)
    out = loss(batch)
    return float((out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).detach())


def rollout_setup(starts: int, members: int):
    data = collect_dataset("HalfCheetah-v5", 2000, seed=0, progress=False)
    torch.manual_seed(0)
    model = GaussianEnsemble(DO, DA, num_members=members, stats=data.stats)
    loss = make_maple_loss(DO, DA)
    return data, model, loss, starts


def run_rollout(data, model, loss, starts: int, horizon: int, precision: str):
    """One seeded round (same starts, members, noise for every precision): (traj, wall s, CPU s)."""
    env = make_model_env(
        model,
        data,
        batch_size=starts,
        recurrent_states=loss.recurrent_states,
        precision=precision,
    )
    env.set_seed(0)
    torch.manual_seed(0)
    with set_exploration_type(ExplorationType.RANDOM):
        t0, c0 = time.perf_counter(), time.process_time()
        traj = imagine(env, None, loss.policy, horizon)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return traj, seconds, cpu


def relative_error(a: torch.Tensor, b: torch.Tensor) -> float:
    """Mean over the H steps of ``mean|a - b| / mean|a|`` (``a`` the float32 reference)."""
    a, b = a.flatten(2) if a.dim() > 2 else a, b.flatten(2) if b.dim() > 2 else b
    dims = tuple(d for d in range(a.dim()) if d != 1)
    err = (a - b).abs().mean(dims) / a.abs().mean(dims).clamp_min(1e-12)
    return float(err.mean())


def bench_updates(steps: int, repeats: int) -> dict:
    batch = fake_segments(256, 10)
    paths = {
        "fp32": grad_stepper(make_loss(True, "fp32", reference=True), fused=False),
        "fast": grad_stepper(make_loss(True, FAST)),
    }
    best = {k: (float("inf"), float("inf")) for k in paths}
    for _ in range(repeats):  # alternate, keep the best of each: robust to the neighbours
        for name, step in paths.items():
            wall, cpu = time_steps(step, batch, steps)
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    ref = summed_loss(make_loss(True, "fp32", reference=True), batch)
    fast = summed_loss(make_loss(True, FAST), batch)
    flat = fake_segments(256, 1)
    mopo = {
        "fp32": time_steps(
            grad_stepper(make_loss(False, "fp32", reference=True), fused=False), flat, steps
        ),
        "fast": time_steps(grad_stepper(make_loss(False, FAST)), flat, steps),
    }
    return {"best": best, "loss_rel": abs(fast - ref) / max(abs(ref), 1e-12), "mopo": mopo}


def bench_rollouts(starts: int, members: int, starts_200: int) -> dict:
    data, model, loss, _ = rollout_setup(starts, members)
    for p in ("fp32", FAST):  # warm-up
        run_rollout(data, model, loss, 1000, 10, p)
    ref, wall32, cpu32 = run_rollout(data, model, loss, starts, 10, "fp32")
    fast, wall, cpu = run_rollout(data, model, loss, starts, 10, FAST)
    obs0 = ref["observation"]
    errors = {
        "rollout_next_obs_rel": relative_error(
            ref["next", "observation"], fast["next", "observation"]
        ),
        "rollout_delta_rel": relative_error(
            ref["next", "observation"] - obs0, fast["next", "observation"] - fast["observation"]
        ),
        "rollout_penalty_rel": relative_error(ref["next", "penalty"], fast["next", "penalty"]),
    }
    data200, model200, loss200, _ = rollout_setup(starts_200, 200)
    _, _, cpu200 = run_rollout(data200, model200, loss200, starts_200, 20, FAST)
    return {
        "fp32": (wall32, cpu32),
        "fast": (wall, cpu),
        "errors": errors,
        "maple200_round_cpu_s": cpu200 * 50_000 / starts_200,
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--starts", type=int, default=50_000)
    p.add_argument("--starts-200", type=int, default=2_000)
    p.add_argument("--members", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    upd = bench_updates(args.steps, args.repeats)
    roll = bench_rollouts(args.starts, args.members, args.starts_200)
    (_, g32), (g_wall, g_fast) = upd["best"]["fp32"], upd["best"]["fast"]
    r32, r_fast = roll["fp32"][1], roll["fast"][1]
    scale = 50_000 / args.starts  # a round is 50,000 starts
    out = {
        "machine": platform.processor() or platform.machine(),
        "threads": args.threads,
        "torch": torch.__version__,
        "clock": "process CPU time, one thread (the *_ms / *_s of fp32 and fast)",
        "load_average_1min": os.getloadavg()[0],
        "grad_step_ms": g_wall,
        "grad_step_cpu_ms": g_fast,
        "grad_step_segments": 256,
        "grad_step_horizon": 10,
        "mopo_grad_step_ms": upd["mopo"]["fast"][0],
        "mopo_grad_step_cpu_ms": upd["mopo"]["fast"][1],
        "mopo_fp32_grad_step_cpu_ms": upd["mopo"]["fp32"][1],
        "rollout_round_s": roll["fast"][0],
        "rollout_round_cpu_s": r_fast,
        "rollout_model_steps_per_s": args.starts * 10 / r_fast,
        "starts": args.starts,
        "horizon": 10,
        "members": args.members,
        "fp32": {"grad_step_ms": g32, "rollout_round_s": r32 * scale},
        "fast": {"grad_step_ms": g_fast, "rollout_round_s": r_fast * scale, "precision": FAST},
        "speedup": {"grad_step": g32 / g_fast, "rollout_round": r32 / r_fast},
        "precision_error": {**roll["errors"], "grad_step_loss_rel": upd["loss_rel"]},
        "epoch_estimate_s": {
            "fp32": (1000 * g32 / 1000 + r32 * scale),
            "fast": (1000 * g_fast / 1000 + r_fast * scale),
            "fast_maple200": (1000 * g_fast / 1000 + roll["maple200_round_cpu_s"]),
        },
        "maple200_round_s": roll["maple200_round_cpu_s"],
    }
    print(json.dumps(to_strict_json(out), indent=1, allow_nan=False))


if __name__ == "__main__":
    main()
