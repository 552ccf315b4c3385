"""Validate first: every check a run needs, done before any collection, training or writing.

A MAPLE run at the paper's scale trains a world model for hours before its first policy update;
a wrong setting found after that wastes all of it. The recipes call these functions first:

* :func:`check_trainer_config`, :func:`check_algo_config`, :func:`check_world_model_config` --
  every entry of the ``trainer``, ``algo`` and ``world_model`` sections (types, ranges, known
  names), each error naming the entry (``trainer.batch_size=0``) and the fix;

The range primitives these are built of are in :mod:`torchrl_maple.ranges`, the dataset checks
in :mod:`torchrl_maple.data.checks`, the world-model file check in
:mod:`torchrl_maple.world_model.file_format` and the resume checks in
:mod:`torchrl_maple.checkpoint`.

All raise :class:`~torchrl_maple.errors.ConfigError`, :class:`~torchrl_maple.errors.DatasetError`
or :class:`~torchrl_maple.errors.CheckpointError`. Sections are plain mappings (the library never
sees hydra).
"""

from __future__ import annotations

from collections.abc import Mapping

from torchrl_maple.data.checks import check_dataset_size
from torchrl_maple.errors import ConfigError, UnknownNameError
from torchrl_maple.ranges import _is_int, layer_widths, number_in, one_of, positive_int

# --------------------------------------------------------------------------- config sections
TRAINER_INTS = (
    "rollout_batch_size",
    "model_pool_size",
    "batch_size",
    "steps_per_epoch",
    "epochs",
    "refresh_every",
    "eval_every",
    "eval_episodes",
    "checkpoint_every",
)


def check_trainer_config(trainer: Mapping, prefix: str = "trainer") -> None:
    """The MAPLE/MOPO trainer section (``recipes/config/trainer``), every entry checked."""
    for name in TRAINER_INTS:
        if name in trainer:
            positive_int(f"{prefix}.{name}", trainer[name])
    positive_int(f"{prefix}.eval_max_steps", trainer.get("eval_max_steps"), optional=True)
    number_in(f"{prefix}.real_ratio", trainer.get("real_ratio", 0.05), 0.0, 1.0)
    number_in(f"{prefix}.lr", trainer.get("lr", 3e-4), 0.0, open_low=True)
    number_in(f"{prefix}.gamma", trainer.get("gamma", 0.99), 0.0, 1.0, open_low=True)
    number_in(f"{prefix}.tau", trainer.get("tau", 5e-3), 0.0, 1.0, open_low=True)
    number_in(f"{prefix}.alpha_init", trainer.get("alpha_init", 1.0), 0.0, open_low=True)
    number_in(f"{prefix}.target_entropy", trainer.get("target_entropy"), optional=True)


def check_algo_config(algo: Mapping, env_id: str | None = None, prefix: str = "algo") -> None:
    """The algorithm section (``recipes/config/algo``): sizes, penalty, member choice and the
    termination rule (``algo.termination``, else ``env_id``'s family) must all be known."""
    from torchrl_maple.envs import get_termination

    if algo.get("context", False):
        positive_int(f"{prefix}.hidden_size", algo.get("hidden_size"))
        positive_int(f"{prefix}.context_dim", algo.get("context_dim"))
    for name in ("actor_hidden", "critic_hidden"):
        if name in algo:
            layer_widths(f"{prefix}.{name}", algo[name])
    positive_int(f"{prefix}.horizon", algo.get("horizon"), optional=True)
    number_in(f"{prefix}.penalty_coef", algo.get("penalty_coef"), 0.0, optional=True)
    number_in(f"{prefix}.penalty_clip", algo.get("penalty_clip"), 0.0, optional=True)
    one_of(f"{prefix}.penalty_over", algo.get("penalty_over", "all"), ("all", "elites"))
    one_of(
        f"{prefix}.member_choice", algo.get("member_choice", "trajectory"), ("trajectory", "step")
    )
    rule = algo.get("termination") or env_id
    if rule is not None:
        try:
            get_termination(rule)
        except (KeyError, ValueError) as err:
            key = f"{prefix}.termination" if algo.get("termination") else "env_id"
            raise UnknownNameError(
                key,
                rule,
                str(err).strip("'\""),
                f"set {prefix}.termination to a known rule (e.g. none)",
            ) from None


def check_world_model_config(
    world_model: Mapping, n_transitions: int | None = None, prefix: str = "world_model"
) -> None:
    """The world-model section: sizes, training settings and, with ``n_transitions``, a dataset
    large enough for its holdout (:func:`check_dataset_size`)."""
    members = world_model.get("num_members", 20)
    positive_int(f"{prefix}.num_members", members)
    elites = world_model.get("num_elites")
    if elites is not None and (not _is_int(elites) or not 1 <= elites <= members):
        raise ConfigError(
            f"{prefix}.num_elites", elites, f"must be in [1, num_members={members}]", "or null"
        )
    for name in ("hidden", "layers", "patience", "batch_size"):
        if name in world_model:
            positive_int(f"{prefix}.{name}", world_model[name])
    positive_int(f"{prefix}.max_epochs", world_model.get("max_epochs"), optional=True)
    positive_int(f"{prefix}.holdout_size", world_model.get("holdout_size"), optional=True)
    number_in(f"{prefix}.lr", world_model.get("lr", 1e-3), 0.0, open_low=True)
    number_in(
        f"{prefix}.max_seconds", world_model.get("max_seconds"), 0.0, open_low=True, optional=True
    )
    number_in(
        f"{prefix}.checkpoint_seconds", world_model.get("checkpoint_seconds"), 0.0, optional=True
    )
    if n_transitions is not None and not world_model.get("path"):
        check_dataset_size(n_transitions, holdout_size=world_model.get("holdout_size"))


def check_maple_config(
    cfg: Mapping, *, env_id: str | None = None, n_transitions: int | None = None
) -> None:
    """A MAPLE/MOPO run's config: ``seed``, the ``trainer``, ``algo`` and ``world_model``
    sections (with ``env_id``: the termination rule; with ``n_transitions``: the dataset size)."""
    seed = cfg.get("seed", 0)
    if not _is_int(seed) or not 0 <= seed <= 2**32 - 1:
        raise ConfigError("seed", seed, f"must be an integer in [0, {2**32 - 1}]", "seed=0")
    check_trainer_config(cfg.get("trainer") or {})
    check_algo_config(cfg.get("algo") or {}, env_id)
    check_world_model_config(cfg.get("world_model") or {}, n_transitions)
