"""The runs a recipe deploys, checked before any policy is loaded or any episode is run.

* :func:`check_run_dir` -- a run directory (or checkpoint file) that exists; with
  ``checkpoint``, one holding a policy checkpoint
  (:data:`~torchrl_maple.deploy.spec.CHECKPOINT_NAMES`);
* :func:`check_merged_table` -- a ``table5.json`` to merge into, evaluated under the same protocol;
* :func:`load_run` -- the policy of a run (:func:`~torchrl_maple.deploy.load_policy`);
* :func:`check_policy_env` -- the env a loaded policy is deployed in fits its sizes.

Each raises :class:`~torchrl_maple.errors.ConfigError` naming the recipe's key and the fix.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torchrl_maple.errors import ConfigError

__all__ = ["check_merged_table", "check_policy_env", "check_run_dir", "load_run"]


def check_run_dir(key: str, value, *, checkpoint: bool = False) -> None:
    """A run directory (or checkpoint file) that exists; with ``checkpoint``, a directory
    holding a policy checkpoint."""
    from torchrl_maple.deploy.spec import CHECKPOINT_NAMES

    fix = f"pass {key}=DIR, the run directory of recipes/maple.py or recipes/offline.py"
    if not value:
        raise ConfigError(key, value, "no run given", fix)
    path = Path(str(value))
    if not path.exists():
        raise ConfigError(key, value, "no such directory or file", fix)
    if checkpoint and path.is_dir() and not any((path / n).is_file() for n in CHECKPOINT_NAMES):
        raise ConfigError(
            key,
            value,
            f"no policy checkpoint in it (looked for {', '.join(CHECKPOINT_NAMES)})",
            fix + " that has written a checkpoint, or a checkpoint file",
        )


def check_merged_table(key: str, value, plain: dict) -> None:
    """``merge=``: none, or a ``table5.json`` of the suite evaluated under this run's protocol
    (``seed``, ``episodes``, ``max_steps``, ``deterministic``; rows that record none are
    compared by ``episodes``), unless ``mix_protocols``."""
    from torchrl_maple.deploy.table5 import read_table5
    from torchrl_maple.summaries import protocol_diffs

    if value is None:
        return
    if not isinstance(value, str) or not value:
        raise ConfigError(key, value, "must be the path of a table5.json", f"{key}=DIR/table5.json")
    table = read_table5(value)  # ResultsError: missing, not JSON, rows without their keys
    if plain.get("mix_protocols"):
        return
    now = {k: plain.get(k) for k in ("seed", "episodes", "max_steps")}
    now["deterministic"] = bool(plain.get("deterministic", True))
    kept = [(r["run_dir"], r.get("protocol") or {"episodes": r["episodes"]}) for r in table["rows"]]
    kept = [(w, {k: v for k, v in p.items() if k != "budget"}) for w, p in kept]
    diffs = protocol_diffs([("this evaluation", now), *kept])
    if diffs:
        first = diffs[0].split(":", 1)[0]
        raise ConfigError(
            first,
            now[first],
            f"the table in {key}={value!r} was evaluated under another protocol, in "
            + "; ".join(diffs)
            + ": one table would mix two protocols",
            f"evaluate with that table's settings, leave out {key}= and evaluate every run "
            "again, or pass mix_protocols=true",
        )


def load_run(run_dir, key: str = "run_dir"):
    """The policy of a run (:func:`~torchrl_maple.deploy.load_policy`); a file that is not a
    policy checkpoint, or one that does not fit its config, is an error naming ``key``."""
    from torchrl_maple.deploy.policy import load_policy
    from torchrl_maple.deploy.spec import PolicyLoadError

    try:
        return load_policy(run_dir)
    except PolicyLoadError as err:
        fix = "pass a run directory of recipes/maple.py or recipes/offline.py, or its checkpoint"
        raise ConfigError(key, run_dir, str(err), fix) from None


def check_policy_env(policy, env_id: str | None, key: str = "env_id") -> str:
    """The env a loaded policy is deployed in (``env_id``, else its training env) has its
    observation and action sizes and continuous actions. Returns the env id."""
    import gymnasium as gym

    from torchrl_maple.data import resolve_gym_id

    env_id = env_id or policy.spec.env_id
    if env_id is None:
        raise ConfigError(key, None, "the policy does not name its env", f"pass {key}=ENV")
    env = gym.make(resolve_gym_id(env_id))
    try:
        box = isinstance(env.action_space, gym.spaces.Box)
        obs = int(np.prod(env.observation_space.shape or (0,)))
        act = int(np.prod(env.action_space.shape or (0,))) if box else None
    finally:
        env.close()
    want = (policy.spec.observation_dim, policy.spec.action_dim)
    if (obs, act) != want:
        raise ConfigError(
            key,
            env_id,
            f"observations of {obs} and {'discrete' if act is None else act} actions, but the "
            f"{policy.spec.algo} policy takes {want[0]} and acts in {want[1]}",
            f"pass the env it was trained in ({policy.spec.env_id}) or one of its sizes",
        )
    return env_id
