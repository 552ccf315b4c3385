"""Gates 1-2 of the claims suite's task rule: reference returns, and the changed worlds picked by
the rule from the behaviour snapshots.

MAPLE's claim under changed dynamics (paper Sec. 6.4, Table 5) can only be tested in worlds that
move a fixed policy's return. The rule written in ``docs/results/claims_cpu/README.md`` ("The
second task: the rule") measures the shipped ``medium`` and ``expert`` snapshots, deterministic,
``--episodes`` episodes seeded ``--seed + i``, in the original world and in every candidate, and
picks:

- **harder**: the smallest change (``|log F|``; between kinds at the same factor, the larger
  drop) that lowers the medium snapshot's normalized score by at least 20 % of its
  original-world score while the expert keeps at least 50 % of its own; no fallback;
- **easier**: the smallest change that raises the medium's score by at least 10 % while the
  expert loses at most 5 %; else the harder world's kind at the inverse factor, flagged
  ``"by_physics_only"``.

Two subcommands::

    python bench/claims_worlds.py references Reacher-v5 --expert SNAP.pt
    python bench/claims_worlds.py worlds Reacher-v5 --medium M.pt --expert E.pt \\
        --harder gear:0.5 gear:0.33 damping:2 --easier gear:2 damping:0.5 --out worlds.json

``references`` gives the random return (a uniform-random policy, 100 episodes, reset seeds
0..99, ``action_space.seed(0)``) and the expert return (the snapshot's stochastic actions, as it
collects data, 50 episodes seeded 10000..10049).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from torchrl_maple.behavior.policy import SnapshotPolicy
from torchrl_maple.data.scores import normalized_score
from torchrl_maple.envs.perturb import PerturbationError, make_perturbed_env, parse_perturbation
from torchrl_maple.errors import MapleError
from torchrl_maple.io import atomic_write_json

HARDER_DROP = 0.20
"""The harder world lowers the medium snapshot's score by at least this share of its own."""
HARDER_EXPERT_KEEPS = 0.50
EASIER_RISE = 0.10
EASIER_EXPERT_LOSES = 0.05


def episode_returns(env_id: str, policy_of, spec=None, episodes: int = 20, seed: int = 0) -> list:
    """Returns of ``episodes`` episodes in ``env_id`` changed by ``spec``; episode ``i`` resets
    with ``seed + i`` and acts with ``policy_of(i)`` (a callable ``obs -> action``)."""
    env = make_perturbed_env(env_id, spec)
    returns = []
    try:
        for i in range(episodes):
            policy = policy_of(i)
            obs, _ = env.reset(seed=seed + i)
            total, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(policy(obs))
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
    finally:
        env.close()
    return returns


def random_returns(env_id: str, episodes: int = 100) -> list:
    """A uniform-random policy's returns: resets seeded ``0..episodes-1``, actions drawn from
    ``action_space`` seeded 0."""
    env = make_perturbed_env(env_id)
    env.action_space.seed(0)
    space = env.action_space
    env.close()
    return episode_returns(env_id, lambda _i: lambda _obs: space.sample(), None, episodes, 0)


def snapshot_returns(env_id, snapshot, spec=None, episodes=20, seed=0, deterministic=True):
    """A behaviour snapshot's returns; its action noise is seeded ``seed + i`` in episode ``i``."""
    return episode_returns(
        env_id,
        lambda i: SnapshotPolicy(snapshot, seed=seed + i, deterministic=deterministic),
        spec,
        episodes,
        seed,
    )


def _single_term(spec: str) -> tuple[str, float]:
    terms = parse_perturbation(spec)
    if len(terms) != 1:
        raise PerturbationError(f"candidate {spec!r} must scale one parameter, got {terms}")
    return next(iter(terms.items()))


def pick_worlds(scores: dict, harder: list, easier: list) -> dict:
    """Apply the rule to normalized scores ``{world: {"medium": s, "expert": s}}``, where
    ``"original"`` is one of the worlds and ``harder`` / ``easier`` list the candidate specs.

    Returns ``{"harder": spec | None, "easier": spec | None, "easier_by_physics_only": bool,
    "qualified": {...}}``; ``harder`` is None when no candidate qualifies (the gate fails).

    Examples:
        >>> s = {"original": {"medium": 40, "expert": 90}, "gear:0.5": {"medium": 30, "expert": 80},
        ...      "gear:0.25": {"medium": 5, "expert": 60}, "gear:2": {"medium": 41, "expert": 90}}
        >>> pick_worlds(s, ["gear:0.5", "gear:0.25"], ["gear:2"])["harder"]
        'gear:0.5'
    """
    base = scores["original"]
    m0, e0 = base["medium"], base["expert"]
    if not (m0 > 0 and e0 > 0):
        raise MapleError(
            f"the rule reads changes as shares of the original-world scores, which must be "
            f"positive; got medium {m0}, expert {e0}: check the snapshots and the references"
        )

    def size(spec):
        return abs(math.log(_single_term(spec)[1]))

    hard = [
        s
        for s in harder
        if (m0 - scores[s]["medium"]) >= HARDER_DROP * m0
        and scores[s]["expert"] >= HARDER_EXPERT_KEEPS * e0
    ]
    easy = [
        s
        for s in easier
        if (scores[s]["medium"] - m0) >= EASIER_RISE * m0
        and scores[s]["expert"] >= (1 - EASIER_EXPERT_LOSES) * e0
    ]
    chosen_hard = min(hard, key=lambda s: (size(s), scores[s]["medium"])) if hard else None
    chosen_easy = min(easy, key=lambda s: (size(s), -scores[s]["medium"])) if easy else None
    by_physics = False
    if chosen_easy is None and chosen_hard is not None:
        kind, factor = _single_term(chosen_hard)
        chosen_easy, by_physics = f"{kind}:{1 / factor:g}", True
    return {
        "harder": chosen_hard,
        "easier": chosen_easy,
        "easier_by_physics_only": by_physics,
        "qualified": {"harder": hard, "easier": easy},
    }


def _summary(env_id: str, returns: list) -> dict:
    mean = float(np.mean(returns))
    return {
        "mean": round(mean, 3),
        "std": round(float(np.std(returns)), 3),
        "normalized": round(float(normalized_score(mean, env_id)), 2),
    }


def _references(args) -> dict:
    rand = random_returns(args.env, 100)
    expert = snapshot_returns(args.env, args.expert, None, 50, 10000, deterministic=False)
    return {
        "env_id": args.env,
        "random": {"mean": round(float(np.mean(rand)), 2), "std": round(float(np.std(rand)), 2)},
        "expert": {
            "mean": round(float(np.mean(expert)), 2),
            "std": round(float(np.std(expert)), 2),
        },
    }


def _worlds(args) -> dict:
    worlds = list(dict.fromkeys(["original", *args.harder, *args.easier]))  # each once
    table = {}
    for world in worlds:
        spec = None if world == "original" else world
        row = {}
        for name, snap in (("medium", args.medium), ("expert", args.expert)):
            row[name] = _summary(
                args.env, snapshot_returns(args.env, snap, spec, args.episodes, args.seed)
            )
        table[world] = row
        print(world, json.dumps(row), flush=True)
    scores = {w: {k: v["normalized"] for k, v in row.items()} for w, row in table.items()}
    choice = pick_worlds(scores, args.harder, args.easier)
    return {
        "env_id": args.env,
        "episodes": args.episodes,
        "seed": args.seed,
        "deterministic": True,
        "worlds": table,
        "choice": choice,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ref = sub.add_parser("references", help="random and expert returns of a task")
    ref.add_argument("env")
    ref.add_argument("--expert", type=Path, required=True)
    wor = sub.add_parser("worlds", help="measure the candidate worlds and apply the rule")
    wor.add_argument("env")
    wor.add_argument("--medium", type=Path, required=True)
    wor.add_argument("--expert", type=Path, required=True)
    wor.add_argument("--harder", nargs="+", required=True)
    wor.add_argument("--easier", nargs="+", required=True)
    wor.add_argument("--episodes", type=int, default=20)
    wor.add_argument("--seed", type=int, default=0)
    for p in (ref, wor):
        p.add_argument("--out", type=Path, help="also write the result here (JSON)")
    args = parser.parse_args(argv)
    try:
        for path in [args.expert] + ([args.medium] if args.command == "worlds" else []):
            if not path.is_file():
                raise FileNotFoundError(f"snapshot {path} does not exist: pass a snapshot file")
        if args.command == "worlds":
            if args.episodes < 2:
                raise MapleError("--episodes must be at least 2")
            for spec in [*args.harder, *args.easier]:
                _single_term(spec)
        result = _references(args) if args.command == "references" else _worlds(args)
    except (MapleError, FileNotFoundError, KeyError) as err:
        print(f"claims_worlds: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result if args.command == "references" else result["choice"]))
    if args.out:
        atomic_write_json(result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
