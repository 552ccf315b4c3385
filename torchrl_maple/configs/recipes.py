"""Typed configs of the recipes' own settings: each checks its values once, before any work.

``recipes/<name>.py`` builds its config with ``<Name>Config.from_config(cfg)`` as its first
line: the run settings and switches first (:func:`~torchrl_maple.configs.run.check_run_settings`),
then the config's own fields in ``__post_init__`` (counts are integers ``>= 1``, floats finite,
names known, lists non-empty and without repeats, files present), so that a bad value ends in
one :class:`~torchrl_maple.errors.ConfigError` line naming the key, its value and the fix. A
field the YAML leaves out is ``None`` (as if the key were ``null``), or the section empty.

What needs the layers above (a run directory's policy checkpoint, a baseline's
hyper-parameters) is checked next to its owner (:mod:`torchrl_maple.deploy.runs`,
:mod:`torchrl_maple.baselines.hparams`) and composed by the recipe itself.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from torchrl_maple.configs.base import SectionConfig
from torchrl_maple.configs.run import check_bool, check_run_settings, check_seed
from torchrl_maple.data.checks import check_dataset_config, check_env_id
from torchrl_maple.envs.perturb import check_perturbation
from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import int_list, layer_widths, name_list, number_in, one_of, positive_int

__all__ = [
    "BehaviorRunConfig",
    "CollectConfig",
    "DatasetConfig",
    "EvaluateConfig",
    "HiddenStatesConfig",
    "OfflineRunConfig",
    "RecipeConfig",
    "TreasureConfig",
    "WorldModelRunConfig",
    "check_not_a_file",
]


def check_not_a_file(key: str, value) -> None:
    """A folder to write into (made if missing) must not be an existing file."""
    if value is not None and Path(str(value)).is_file():
        raise ConfigError(key, value, "is a file, not a folder", f"pass {key}=DIR (or null)")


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


def _plain(cfg) -> dict:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg)


@dataclass
class RecipeConfig(SectionConfig):
    """A recipe's top-level settings. :meth:`from_config` checks the run settings (``seed``,
    ``threads``, ``device``, ``precision``) and the :attr:`switches` the config has first."""

    switches: ClassVar[tuple[str, ...]] = ()
    """The recipe's on/off switches (each ``true`` or ``false``)."""

    @classmethod
    def from_config(
        cls, cfg: Mapping[str, Any], prefixes: Mapping[str, str] | None = None, **overrides
    ):
        """The config of a recipe's config (a ``DictConfig`` or a plain dict), checked."""
        plain = _plain(cfg)
        check_run_settings(plain, cls.switches)
        return super().from_config(plain, prefixes, **overrides)


@dataclass
class DatasetConfig(SectionConfig):
    """The ``dataset`` group: a path (an existing file, not a folder), the env of the data and
    the uniform-random collection settings."""

    section: ClassVar[str] = "dataset"
    path: Any = None
    env_id: Any = None
    generate_env: Any = None
    generate: Any = False
    generate_size: Any = 1
    generate_seed: Any = 0

    _target_: str = "torchrl_maple.configs.recipes.DatasetConfig"

    def check(self) -> None:
        check_dataset_config(self.to_dict(), self.key("path").rsplit(".", 1)[0])
        check_bool(self.key("generate"), self.generate)
        positive_int(self.key("generate_size"), self.generate_size)
        check_seed(self.key("generate_seed"), self.generate_seed)


@dataclass
class WorldModelRunConfig(RecipeConfig):
    """``recipes/train_world_model.py`` and ``recipes/maple.py``: the env, the dataset group
    and the checkpoint folder (the sections: :func:`~torchrl_maple.configs.maple_configs`)."""

    switches: ClassVar[tuple[str, ...]] = ("progress", "resume", "allow_env_mismatch")
    env_id: Any = None
    dataset: Any = None
    checkpoint_dir: Any = None

    _target_: str = "torchrl_maple.configs.recipes.WorldModelRunConfig"

    def check(self) -> None:
        check_env_id("env_id", self.env_id)
        DatasetConfig.from_config({"dataset": self.dataset or {}})
        check_not_a_file("checkpoint_dir", self.checkpoint_dir)


@dataclass
class OfflineRunConfig(RecipeConfig):
    """``recipes/offline.py``: the env, the dataset group, the batch and the evaluation length
    (the baseline's ``algo.hparams``: :func:`~torchrl_maple.baselines.hparams.check_hparams`)."""

    switches: ClassVar[tuple[str, ...]] = ("progress", "resume", "allow_env_mismatch")
    env_id: Any = None
    dataset: Any = None
    batch_size: Any = None
    eval_max_steps: Any = None

    _target_: str = "torchrl_maple.configs.recipes.OfflineRunConfig"

    def check(self) -> None:
        check_env_id("env_id", self.env_id)
        DatasetConfig.from_config({"dataset": self.dataset or {}})
        positive_int("batch_size", self.batch_size)
        positive_int("eval_max_steps", self.eval_max_steps, optional=True)


@dataclass
class EvaluateConfig(RecipeConfig):
    """``recipes/evaluate.py``: the suite, episodes, env, perturbation and the list of runs
    (that each run has a checkpoint: :func:`~torchrl_maple.deploy.runs.check_run_dir`)."""

    switches: ClassVar[tuple[str, ...]] = ("progress", "deterministic", "original", "mix_protocols")
    suite: Any = None
    episodes: Any = None
    max_steps: Any = None
    env_id: Any = None
    perturb: Any = None
    runs: Any = None
    run_dir: Any = None

    _target_: str = "torchrl_maple.configs.recipes.EvaluateConfig"

    def check(self) -> None:
        one_of("suite", self.suite, (None, "table5"))
        positive_int("episodes", self.episodes)
        positive_int("max_steps", self.max_steps, optional=True)
        check_env_id("env_id", self.env_id)
        check_perturbation("perturb", self.perturb)
        if self.suite:
            runs = self.run_list()
            if not runs:
                raise ConfigError(
                    "runs", [], "suite=table5 needs run directories", "runs=[DIR1,DIR2,...]"
                )
            name_list("runs", runs, example="runs=[DIR1,DIR2]")

    def run_list(self) -> list:
        """The suite's runs: ``runs``, else ``[run_dir]`` (empty without either)."""
        return self.runs or ([self.run_dir] if self.run_dir else [])


@dataclass
class HiddenStatesConfig(RecipeConfig):
    """``recipes/hidden_states.py``: counts, steps to project, start states, files (the run's
    checkpoint: :func:`~torchrl_maple.deploy.runs.check_run_dir`)."""

    switches: ClassVar[tuple[str, ...]] = ("deterministic",)
    num_states: Any = None
    members: Any = None
    horizon: Any = None
    pca_steps: Any = None
    start_hidden: Any = None
    out: Any = None
    dataset_path: Any = None
    world_model_path: Any = None

    _target_: str = "torchrl_maple.configs.recipes.HiddenStatesConfig"

    def check(self) -> None:
        for key in ("num_states", "members", "horizon"):
            positive_int(key, getattr(self, key))
        int_list("pca_steps", self.pca_steps, minimum=1, maximum=self.horizon)
        one_of("start_hidden", self.start_hidden, ("offline", "zero"))
        check_not_a_file("out", self.out)
        for key in ("dataset_path", "world_model_path"):
            value = getattr(self, key)
            if value is not None and not Path(str(value)).is_file():
                raise ConfigError(key, value, "no such file", f"pass {key}=FILE or null")


@dataclass
class CollectConfig(RecipeConfig):
    """``recipes/collect.py``: size, files, the suite's envs, the snapshots' folder (the env,
    quality and snapshots are checked by ``plan_jobs``)."""

    switches: ClassVar[tuple[str, ...]] = ("overwrite",)
    size: Any = None
    out_dir: Any = None
    out: Any = None
    suite: Any = None
    suite_envs: Any = None
    snapshot_root: Any = None

    _target_: str = "torchrl_maple.configs.recipes.CollectConfig"

    def check(self) -> None:
        positive_int("size", self.size)
        check_not_a_file("out_dir", self.out_dir)
        if self.out is not None and Path(str(self.out)).is_dir():
            raise ConfigError("out", self.out, "is a folder", "pass out=FILE.hdf5 (or null)")
        if self.suite == "mujoco":
            name_list("suite_envs", self.suite_envs, example="suite_envs=[Hopper-v5]")
        root = self.snapshot_root
        if root is not None and not Path(str(root)).is_dir():
            raise ConfigError(
                "snapshot_root", root, "no such folder", "pass a folder with manifest.json, or null"
            )


SAC_INTS = ("total_steps", "batch_size", "utd", "buffer_size", "eval_every", "eval_episodes")
"""The behaviour SAC's counts (integers >= 1)."""


@dataclass
class BehaviorRunConfig(RecipeConfig):
    """``recipes/behavior.py``: the ``sac`` section, the target and the folders (a run to
    summarise without training: :func:`~torchrl_maple.deploy.runs.check_run_dir`)."""

    switches: ClassVar[tuple[str, ...]] = ("resume", "train", "publish")
    sac: Any = None
    medium_target: Any = None
    steps_after_target: Any = None
    n_replay: Any = 1
    run_dir: Any = None
    publish_root: Any = None

    _target_: str = "torchrl_maple.configs.recipes.BehaviorRunConfig"

    def check(self) -> None:
        sac = self.sac or {}
        _section("sac", sac, (*SAC_INTS, "checkpoint_every"), ("init_random_steps",))
        for name in ("lr", "tau"):
            number_in(f"sac.{name}", sac.get(name, 1e-3), 0.0, open_low=True)
        number_in("sac.gamma", sac.get("gamma", 0.99), 0.0, 1.0, open_low=True)
        number_in("medium_target", self.medium_target, optional=True)
        positive_int("steps_after_target", self.steps_after_target, optional=True)
        positive_int("n_replay", self.n_replay, minimum=0)
        check_not_a_file("run_dir", self.run_dir)
        check_not_a_file("publish_root", self.publish_root)


@dataclass
class TreasureConfig(RecipeConfig):
    """``recipes/treasure.py``: the world probabilities and every section's numbers."""

    world_probs: Any = None
    env: Any = None
    ppo: Any = None
    adaptable: Any = None
    conservative: Any = None
    eval: Any = None

    _target_: str = "torchrl_maple.configs.recipes.TreasureConfig"

    def check(self) -> None:
        probs = self.world_probs
        if probs is not None:
            bad = not isinstance(probs, list) or len(probs) != 3
            for p in [] if bad else probs:
                number_in("world_probs", p, 0.0)
            if bad or sum(probs) <= 0:
                raise ConfigError(
                    "world_probs", probs, "must be 3 probabilities (ghost, nothing, treasure)",
                    "world_probs=[0.2,0.3,0.5] or null (uniform)",
                )  # fmt: skip
        _section("env", self.env or {}, ("horizon",))
        ppo = self.ppo or {}
        _section("ppo", ppo, ("num_envs", "epochs", "minibatches"))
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
        conservative = self.conservative or {}
        number_in("conservative.unknown_penalty", conservative.get("unknown_penalty", 0.0), 0.0)
        _section("adaptable", self.adaptable or {}, ("iterations", "hidden_size", "context_dim"))
        _section("conservative", conservative, ("iterations",))
        _section("eval", self.eval or {}, ("num_envs", "every"))


RECIPE_CONFIGS = {
    "dataset": DatasetConfig,
    "world_model_run": WorldModelRunConfig,
    "offline_run": OfflineRunConfig,
    "evaluate": EvaluateConfig,
    "hidden_states": HiddenStatesConfig,
    "collect": CollectConfig,
    "behavior_run": BehaviorRunConfig,
    "treasure": TreasureConfig,
}
"""The recipes' configs by name (``maple_schema/<name>`` in hydra's ``ConfigStore``)."""
