"""A diagnostic dataset: a shipped snapshot's actions with added Gaussian noise.

D4RL's MuJoCo data sample the behaviour SAC's own tanh-Gaussian and add nothing (Fu et al.,
2020; ``bench/dataset_audit.py``). Where that policy saturates its tanh, as this project's
HalfCheetah medium snapshot does (2 % of its action variance is sampling noise), each state is
seen with almost one action only. This script writes the same snapshot's data with
``N(0, noise^2)`` added to every sampled action (clipped to the bounds) so that a learner can be
run on both and the effect of per-state action coverage measured. Not D4RL's protocol: the
file's metadata names it (``behavior: medium+gauss(<noise>)``, ``protocol: action-noise``).

    OMP_NUM_THREADS=1 python bench/action_coverage.py --env HalfCheetah-v5 --noise 0.3 \\
        --size 200000 --out ROOT/halfcheetah-medium-noise0.3-v5.hdf5
    python bench/vs_d3rlpy.py --dataset ROOT/halfcheetah-medium-noise0.3-v5.hdf5 \\
        --task halfcheetah-medium --algos td3bc --updates 5000 --eval-every 1000

Prints one JSON object: the file, its return and the share of the action variance that is
noise, ``sum_d Var(a_d - mu_d(s)) / sum_d Var(a_d)`` with ``mu(s)`` the noiseless ``tanh(loc)``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from dataset_audit import policy_noise  # bench/, beside this script

from torchrl_maple.behavior.manifest import snapshot_file
from torchrl_maple.behavior.policy import SnapshotPolicy
from torchrl_maple.data import collect_dataset, normalized_score


class NoisyPolicy:
    """``policy(obs) + N(0, noise^2)``, seeded; ``collect_dataset`` clips to the bounds."""

    def __init__(self, policy: SnapshotPolicy, noise: float, seed: int):
        self.policy, self.noise = policy, float(noise)
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action = self.policy(obs)
        return action + self.noise * self.rng.standard_normal(action.shape).astype(action.dtype)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--snapshot", default="medium")
    p.add_argument("--noise", type=float, required=True, help="std of the added Gaussian (>= 0)")
    p.add_argument("--size", type=int, default=200_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    if not args.noise >= 0 or args.size < 1:
        print("error: --noise must be >= 0 and --size >= 1", file=sys.stderr)
        raise SystemExit(2)
    if Path(args.out).exists():
        print(f"error: --out {args.out} exists; remove it or choose another", file=sys.stderr)
        raise SystemExit(2)
    torch.set_num_threads(1)
    path = snapshot_file(args.env, args.snapshot)
    snapshot = SnapshotPolicy(path, seed=args.seed)
    behavior = f"{args.snapshot}+gauss({args.noise:g})"
    ds = collect_dataset(
        args.env,
        args.size,
        seed=args.seed,
        policy=NoisyPolicy(snapshot, args.noise, args.seed),
        behavior=behavior,
        path=args.out,
        extra_metadata={"protocol": "action-noise", "action_noise_std": args.noise},
        progress=False,
    )
    ret = ds.metadata.get("behavior_return_mean")
    out = {
        "out": args.out,
        "behavior": behavior,
        "return_mean": ret,
        "normalized": None if ret is None else round(float(normalized_score(ret, args.env)), 1),
        "noise_share_of_action_variance": round(policy_noise(ds.data, path)["noise_share"], 3),
    }
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
