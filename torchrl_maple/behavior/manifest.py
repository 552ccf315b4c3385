"""The shipped behaviour snapshots and their manifest, and how a training run picks them.

D4RL (Fu et al., 2020) made its MuJoCo datasets with snapshots of one online SAC run: ``random``
(the initialisation), ``medium`` (stopped at about a third of expert return), ``expert`` (the
trained agent), and the replay buffer up to ``medium``. From the evaluations of a run
(:class:`~torchrl_maple.behavior.train.SACTrainer` writes one snapshot per evaluation) we take:
``random`` = the step-0 snapshot; ``medium`` = the first whose return reaches the medium target;
``replay_1..k`` = ``k`` snapshots evenly spaced before ``medium`` (step 0 included);
``expert`` = the best one. ``manifest.json`` records, per env, each snapshot's file, training step,
evaluation return mean/std, its SHA-256 and size, and the run's seed and training time.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

from torchrl_maple.errors import UnknownNameError
from torchrl_maple.io import atomic_write_json

SNAPSHOT_DIR = Path(__file__).resolve().parent / "snapshots"
MANIFEST_NAME = "manifest.json"
EVALS = "evals.json"  # a training run's evaluations, written by SACTrainer
MAX_SNAPSHOT_BYTES = 1_000_000
MEDIUM_TARGETS = {
    "HalfCheetah-v5": 4770.0,
    "Hopper-v5": 1420.0,
    "Walker2d-v5": 3200.0,
    "Pendulum-v1": -680.0,
    "InvertedDoublePendulum-v5": 4700.0,
    "Reacher-v5": -23.25,
    "Pusher-v5": -91.53,
    "MountainCarContinuous-v0": -16.97,
    "Swimmer-v5": 25.55,
}
"""About D4RL's medium-v2 returns (halfcheetah, hopper, walker2d): the default medium targets.
The claims suite's tasks (no D4RL data): half-way between the uniform-random policy's and the
best snapshot's return (docs/results/claims_cpu/README.md)."""


def select_snapshots(evals: list[dict], target: float, n_replay: int = 4) -> dict:
    """Pick ``random``, ``replay_*``, ``medium`` and ``expert`` among a run's evaluations.

    If no evaluation reaches ``target``, ``medium`` is the one closest to it and the result's
    ``"medium_target_reached"`` is False (the manifest says so).

    Examples:
        >>> ev = [{"step": s, "return_mean": r} for s, r in [(0, 5), (10, 50), (20, 120), (30, 90)]]
        >>> sel = select_snapshots(ev, target=100, n_replay=2)
        >>> [sel["snapshots"][k]["step"] for k in ("random", "replay_1", "replay_2", "medium")]
        [0, 0, 10, 20]
    """
    if not evals or evals[0]["step"] != 0:
        raise ValueError("the evaluations must start with the step-0 (random initialisation) one")
    reached = [e for e in evals if e["return_mean"] >= target]
    medium = reached[0] if reached else min(evals, key=lambda e: abs(e["return_mean"] - target))
    before = [e for e in evals if e["step"] < medium["step"]] or [evals[0]]
    k = min(n_replay, len(before))
    picks = [before[round(i * (len(before) - 1) / max(k - 1, 1))] for i in range(k)]
    chosen = {
        "random": evals[0],
        "medium": medium,
        "expert": max(evals, key=lambda e: e["return_mean"]),
    }
    chosen.update({f"replay_{i + 1}": e for i, e in enumerate(picks)})
    return {"snapshots": chosen, "medium_target_reached": bool(reached)}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_manifest(root: str | os.PathLike = SNAPSHOT_DIR) -> dict:
    """The manifest at ``root/manifest.json`` (``{}`` if none has been written yet)."""
    path = Path(root) / MANIFEST_NAME
    return json.loads(path.read_text()) if path.is_file() else {}


def load_run_evals(run_dir: str | os.PathLike) -> dict:
    """The ``evals.json`` of a training run (``env_id``, ``config``, ``evals``), even one still
    training; a clear ``FileNotFoundError`` if ``run_dir`` holds none."""
    path = Path(run_dir) / EVALS
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} does not exist: run recipes/behavior.py with run_dir={run_dir} first"
        )
    return json.loads(path.read_text())


def publish_run(
    run_dir: str | os.PathLike,
    *,
    target: float | None = None,
    n_replay: int = 4,
    root: str | os.PathLike = SNAPSHOT_DIR,
) -> dict:
    """Copy the chosen snapshots of ``run_dir`` to ``root/<env_id>/`` and update the manifest.

    Returns the env's manifest entry. ``target`` defaults to :data:`MEDIUM_TARGETS`.
    """
    run_dir, root = Path(run_dir), Path(root)
    record = load_run_evals(run_dir)
    env_id, evals = record["env_id"], record["evals"]
    if target is None:
        if env_id not in MEDIUM_TARGETS:
            raise KeyError(f"no default medium target for {env_id}; pass target=")
        target = MEDIUM_TARGETS[env_id]
    selection = select_snapshots(evals, float(target), n_replay)
    (root / env_id).mkdir(parents=True, exist_ok=True)
    snapshots = {}
    for name, ev in selection["snapshots"].items():
        dest = root / env_id / f"{name}.pt"
        shutil.copyfile(run_dir / "snapshots" / ev["snapshot"], dest)
        snapshots[name] = {
            "file": f"{env_id}/{name}.pt",
            "step": ev["step"],
            "return_mean": round(ev["return_mean"], 2),
            "return_std": round(ev["return_std"], 2),
            "eval_episodes": ev["episodes"],
            "bytes": dest.stat().st_size,
            "sha256": _sha256(dest),
        }
    entry = {
        "env_id": env_id,
        "seed": record["config"]["seed"],
        "medium_target": float(target),
        "medium_target_reached": selection["medium_target_reached"],
        "training_steps": evals[-1]["step"],
        "training_time_s": evals[-1]["train_time_s"],
        "evaluation": "stochastic actions (as collected), mean/std over eval_episodes episodes",
        "config": record["config"],
        "snapshots": snapshots,
    }
    manifest = load_manifest(root)
    manifest[env_id] = entry
    atomic_write_json(dict(sorted(manifest.items())), root / MANIFEST_NAME)
    return entry


def check_manifest(root: str | os.PathLike = SNAPSHOT_DIR) -> list[str]:
    """Problems with the shipped snapshots (missing files, checksum or size mismatch, > 1 MB).

    An empty list means the manifest matches the files.
    """
    root, problems = Path(root), []
    for env_id, entry in load_manifest(root).items():
        for name, snap in entry["snapshots"].items():
            path = root / snap["file"]
            if not path.is_file():
                problems.append(f"{env_id}/{name}: {path} is missing")
                continue
            size = path.stat().st_size
            if size != snap["bytes"] or size > MAX_SNAPSHOT_BYTES:
                problems.append(
                    f"{env_id}/{name}: {size} bytes (manifest {snap['bytes']}, "
                    f"limit {MAX_SNAPSHOT_BYTES})"
                )
            if _sha256(path) != snap["sha256"]:
                problems.append(f"{env_id}/{name}: SHA-256 differs from the manifest")
    return problems


def snapshot_file(env_id: str, name: str, root: str | os.PathLike = SNAPSHOT_DIR) -> Path:
    """Path of the shipped snapshot ``name`` (``random``, ``medium``, ``expert``, ``replay_k``)."""
    manifest = load_manifest(root)
    if env_id not in manifest:
        raise UnknownNameError(
            "env",
            env_id,
            f"no behaviour snapshots in {Path(root) / MANIFEST_NAME} (have: {sorted(manifest)})",
            f"train them with recipes/behavior.py env={env_id} publish=true",
        )
    snaps = manifest[env_id]["snapshots"]
    if name not in snaps:
        raise UnknownNameError(
            "snapshot", name, f"{env_id} has no such snapshot (have: {sorted(snaps)})"
        )
    return Path(root) / snaps[name]["file"]
