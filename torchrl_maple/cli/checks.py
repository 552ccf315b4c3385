"""Each recipe's config checked first: one clear error (exit status 2) before any work.

``recipes/<name>.py`` calls ``check_<name>(cfg)`` as its first line. Every user-facing key of
the recipe is checked here (counts are integers ``>= 1``, seeds ``>= 0``, floats finite, names
known, lists non-empty and without repeats, switches boolean, files present), so that a bad
value ends in one :class:`~torchrl_maple.errors.ConfigError` line that names the key, its value
and the fix, never in a traceback from deep inside a collection or a training run. Checks that
need the data (dims, size, env) run once it is read; the MAPLE/MOPO run's sections are checked
by their typed configs (:mod:`torchrl_maple.configs`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from torchrl_maple.configs.run import check_bool, check_run_settings, check_seed
from torchrl_maple.errors import ConfigError, UnknownNameError
from torchrl_maple.ranges import int_list, layer_widths, name_list, number_in, one_of, positive_int

__all__ = [
    "check_behavior",
    "check_collect",
    "check_dataset_config",
    "check_env_id",
    "check_evaluate",
    "check_hparams",
    "check_hidden_states",
    "check_offline",
    "check_perturbation",
    "check_policy_env",
    "check_treasure",
    "check_world_model_run",
    "load_run",
]


def _plain(cfg) -> dict:
    return OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg)


def check_env_id(key: str, value, *, optional: bool = True) -> None:
    """``value`` is a gymnasium id (or an alias such as ``halfcheetah``) that can be made."""
    from torchrl_maple.data import resolve_gym_id

    if value is None and optional:
        return
    if not isinstance(value, str) or not value:
        raise ConfigError(key, value, "must be a gymnasium id", f"{key}=HalfCheetah-v5")
    try:
        resolve_gym_id(value)
    except (KeyError, ValueError) as err:
        problem = err.problem if isinstance(err, ConfigError) else str(err).strip("'\"")
        fix = "pass a registered gymnasium id such as HalfCheetah-v5, Hopper-v5 or Walker2d-v5"
        raise UnknownNameError(key, value, problem, fix) from None


def check_dataset_config(dataset: Mapping, prefix: str = "dataset") -> None:
    """The ``dataset`` group: a path (an existing file, not a folder), the env of the data and
    the uniform-random collection settings."""
    path = dataset.get("path")
    if path is not None and Path(str(path)).is_dir():
        raise ConfigError(
            f"{prefix}.path", path, "is a folder", "pass a D4RL-format .hdf5 file inside it"
        )
    check_env_id(f"{prefix}.env_id", dataset.get("env_id"))
    check_env_id(f"{prefix}.generate_env", dataset.get("generate_env"))
    check_bool(f"{prefix}.generate", dataset.get("generate", False))
    positive_int(f"{prefix}.generate_size", dataset.get("generate_size", 1))
    check_seed(f"{prefix}.generate_seed", dataset.get("generate_seed", 0))


def check_world_model_run(cfg: DictConfig) -> None:
    """``recipes/train_world_model.py`` and ``recipes/maple.py``: the run settings
    (:class:`~torchrl_maple.configs.RunSettings`) and the dataset group (the sections are
    checked by their typed configs, :func:`~torchrl_maple.configs.maple_configs`)."""
    plain = _plain(cfg)
    check_run_settings(plain, ("progress", "resume", "allow_env_mismatch"))
    check_env_id("env_id", plain.get("env_id"))
    check_dataset_config(plain.get("dataset") or {})
    _not_a_file("checkpoint_dir", plain.get("checkpoint_dir"))


def _not_a_file(key: str, value) -> None:
    """A folder to write into (made if missing) must not be an existing file."""
    if value is not None and Path(str(value)).is_file():
        raise ConfigError(key, value, "is a file, not a folder", f"pass {key}=DIR (or null)")


def check_offline(cfg: DictConfig) -> None:
    """``recipes/offline.py``: run settings, dataset, batch, evaluation length, hparams."""
    plain = _plain(cfg)
    check_run_settings(plain, ("progress", "resume", "allow_env_mismatch"))
    check_env_id("env_id", plain.get("env_id"))
    check_dataset_config(plain.get("dataset") or {})
    positive_int("batch_size", plain.get("batch_size"))
    positive_int("eval_max_steps", plain.get("eval_max_steps"), optional=True)
    algo = plain.get("algo") or {}
    check_hparams(str(algo.get("name")), algo.get("hparams") or {})


def check_evaluate(cfg: DictConfig) -> None:
    """``recipes/evaluate.py``: the run(s) to load, the perturbation, episodes, env."""
    plain = _plain(cfg)
    check_run_settings(plain, ("progress", "deterministic", "original", "mix_protocols"))
    one_of("suite", plain.get("suite"), (None, "table5"))
    positive_int("episodes", plain.get("episodes"))
    positive_int("max_steps", plain.get("max_steps"), optional=True)
    check_env_id("env_id", plain.get("env_id"))
    check_perturbation("perturb", plain.get("perturb"))
    if plain.get("suite"):
        runs = plain.get("runs") or ([plain["run_dir"]] if plain.get("run_dir") else [])
        if not runs:
            raise ConfigError(
                "runs", [], "suite=table5 needs run directories", "runs=[DIR1,DIR2,...]"
            )
        name_list("runs", runs, example="runs=[DIR1,DIR2]")
        for i, run in enumerate(runs):
            _run_dir(f"runs[{i}]", run, checkpoint=True)
        _merged_table("merge", plain.get("merge"), plain)
    else:
        _run_dir("run_dir", plain.get("run_dir"), checkpoint=True)


def _merged_table(key: str, value, plain: dict) -> None:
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


def check_perturbation(key: str, value) -> None:
    """A changed-dynamics spec (``gravity:0.5``, ``[mass:1.5,friction:0.5]``) that parses."""
    from torchrl_maple.envs.perturb import (
        FACTOR_RANGE,
        PERTURB_FIELDS,
        PerturbationError,
        parse_perturbation,
    )

    try:
        parse_perturbation(value)
    except PerturbationError as err:
        why = str(err).split(": ", 1)[-1].split("; write terms")[0]
        raise ConfigError(
            key,
            value,
            why,
            f"write {key}=field:factor with field in ({', '.join(PERTURB_FIELDS)}) and a factor "
            f"in [{FACTOR_RANGE[0]}, {FACTOR_RANGE[1]}], "
            f"e.g. {key}=gravity:0.5 or {key}=[mass:1.5,friction:0.5]",
        ) from None


def _run_dir(key: str, value, *, checkpoint: bool = False) -> None:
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


def load_run(run_dir, key: str = "run_dir"):
    """The policy of a run (:func:`~torchrl_maple.deploy.load_policy`); a file that is not a
    policy checkpoint, or one that does not fit its config, is an error naming ``key``."""
    from torchrl_maple.deploy import load_policy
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


def check_hidden_states(cfg: DictConfig) -> None:
    """``recipes/hidden_states.py``: run, counts, steps to project, start states, files."""
    plain = _plain(cfg)
    check_run_settings(plain, ("deterministic",))
    _run_dir("run_dir", plain.get("run_dir"), checkpoint=True)
    for key in ("num_states", "members", "horizon"):
        positive_int(key, plain.get(key))
    int_list("pca_steps", plain.get("pca_steps"), minimum=1, maximum=plain["horizon"])
    one_of("start_hidden", plain.get("start_hidden"), ("offline", "zero"))
    _not_a_file("out", plain.get("out"))
    for key in ("dataset_path", "world_model_path"):
        if plain.get(key) is not None and not Path(str(plain[key])).is_file():
            raise ConfigError(key, plain[key], "no such file", f"pass {key}=FILE or null")


def check_collect(cfg: DictConfig) -> None:
    """``recipes/collect.py``: size, seed, the suite's envs, switches (the env, quality and
    snapshots are checked by ``plan_jobs``)."""
    plain = _plain(cfg)
    check_run_settings(plain, ("overwrite",))
    positive_int("size", plain.get("size"))
    _not_a_file("out_dir", plain.get("out_dir"))
    if plain.get("out") is not None and Path(str(plain["out"])).is_dir():
        raise ConfigError("out", plain["out"], "is a folder", "pass out=FILE.hdf5 (or null)")
    if plain.get("suite") == "mujoco":
        name_list("suite_envs", plain.get("suite_envs"), example="suite_envs=[Hopper-v5]")
    root = plain.get("snapshot_root")
    if root is not None and not Path(str(root)).is_dir():
        raise ConfigError(
            "snapshot_root", root, "no such folder", "pass a folder with manifest.json, or null"
        )


def _section(key: str, section: Mapping, ints: tuple = (), nonneg: tuple = ()) -> None:
    """A section of numbers and lists of widths: each value finite (lists: ints >= 1), the
    ``ints`` integers >= 1, the ``nonneg`` integers >= 0."""
    for name, value in section.items():
        if isinstance(value, list):
            layer_widths(f"{key}.{name}", value, example=f"{key}.{name}=[64,64]")
        else:
            number_in(f"{key}.{name}", value)
    for name in ints:
        if name in section:
            positive_int(f"{key}.{name}", section[name])
    for name in nonneg:
        if name in section:
            positive_int(f"{key}.{name}", section[name], minimum=0)


UNIT = ("gamma", "tau", "expectile")
"""Hyper-parameters in ``(0, 1]``."""


def check_hparams(algo: str, hparams: Mapping, prefix: str = "algo.hparams") -> None:
    """A baseline's hyper-parameters, each of the type of its default (CORL's): switches
    boolean, widths lists of ints >= 1, counts ints >= 1, learning rates > 0, others >= 0."""
    from torchrl_maple.baselines.losses import DEFAULTS

    defaults = DEFAULTS.get(algo, {})
    for name, value in hparams.items():
        key, default = f"{prefix}.{name}", defaults.get(name)
        if name not in defaults:
            one_of(f"{prefix}", name, sorted(defaults))
        elif isinstance(default, bool):
            check_bool(key, value)
        elif isinstance(default, list):
            layer_widths(key, value)
        elif isinstance(default, int):
            positive_int(key, value)
        elif name in UNIT:
            number_in(key, value, 0.0, 1.0, open_low=True)
        elif name.endswith("lr"):
            number_in(key, value, 0.0, open_low=True)
        else:
            number_in(key, value, 0.0)


SAC_INTS = ("total_steps", "batch_size", "utd", "buffer_size", "eval_every", "eval_episodes")


def check_behavior(cfg: DictConfig) -> None:
    """``recipes/behavior.py``: seed, the ``sac`` section, the target and the switches."""
    plain = _plain(cfg)
    check_run_settings(plain, ("resume", "train", "publish"))
    sac = plain.get("sac") or {}
    _section("sac", sac, (*SAC_INTS, "checkpoint_every"), ("init_random_steps",))
    for name in ("lr", "tau"):
        number_in(f"sac.{name}", sac.get(name, 1e-3), 0.0, open_low=True)
    number_in("sac.gamma", sac.get("gamma", 0.99), 0.0, 1.0, open_low=True)
    number_in("medium_target", plain.get("medium_target"), optional=True)
    positive_int("steps_after_target", plain.get("steps_after_target"), optional=True)
    positive_int("n_replay", plain.get("n_replay", 1), minimum=0)
    _not_a_file("run_dir", plain.get("run_dir"))
    _not_a_file("publish_root", plain.get("publish_root"))
    if not plain.get("train", True):
        _run_dir("run_dir", plain.get("run_dir"))


def check_treasure(cfg: DictConfig) -> None:
    """``recipes/treasure.py``: seed, the world probabilities and every section's numbers."""
    plain = _plain(cfg)
    check_run_settings(plain, ())
    probs = plain.get("world_probs")
    if probs is not None:
        bad = not isinstance(probs, list) or len(probs) != 3
        for p in [] if bad else probs:
            number_in("world_probs", p, 0.0)
        if bad or sum(probs) <= 0:
            raise ConfigError(
                "world_probs", probs, "must be 3 probabilities (ghost, nothing, treasure)",
                "world_probs=[0.2,0.3,0.5] or null (uniform)",
            )  # fmt: skip
    _section("env", plain.get("env") or {}, ("horizon",))
    _section("ppo", plain.get("ppo") or {}, ("num_envs", "epochs", "minibatches"))
    ppo = plain.get("ppo") or {}
    if ppo.get("minibatches", 1) > ppo.get("num_envs", 1):
        raise ConfigError(
            "ppo.minibatches", ppo["minibatches"], f"exceeds ppo.num_envs={ppo['num_envs']}",
            "use at most as many minibatches as envs",
        )  # fmt: skip
    number_in("ppo.lr", ppo.get("lr", 1e-3), 0.0, open_low=True)
    number_in("ppo.gamma", ppo.get("gamma", 1.0), 0.0, 1.0, open_low=True)
    number_in("ppo.lmbda", ppo.get("lmbda", 0.95), 0.0, 1.0)
    for name in ("clip_epsilon", "critic_coeff", "max_grad_norm"):
        number_in(f"ppo.{name}", ppo.get(name, 1.0), 0.0, open_low=True)
    number_in("ppo.entropy_coeff", ppo.get("entropy_coeff", 0.0), 0.0)
    penalty = (plain.get("conservative") or {}).get("unknown_penalty", 0.0)
    number_in("conservative.unknown_penalty", penalty, 0.0)
    _section(
        "adaptable", plain.get("adaptable") or {}, ("iterations", "hidden_size", "context_dim")
    )
    _section("conservative", plain.get("conservative") or {}, ("iterations",))
    _section("eval", plain.get("eval") or {}, ("num_envs", "every"))
