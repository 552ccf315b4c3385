"""Policy readers for the model-free baselines' checkpoints (IQL, CQL, TD3+BC, BC).

The baselines (:mod:`torchrl_maple.baselines`) save the unified checkpoint with ``kind`` = the
algo and the whole loss state (networks and the observation normaliser). Their networks are
rebuilt with the baseline's defaults (``make_baseline``) for the env the run was trained on, and
the loss state is loaded into them; a checkpoint of other widths fails with a clear error. The
deployed policy is the baseline's actor, memoryless: IQL a Gaussian around a tanh mean (its
mean; CORL's deterministic variant has the same parameters, so one reader fits both), CQL
CORL's tanh-Gaussian (``tanh(mean)``), TD3+BC and BC a deterministic ``tanh`` actor. IQL and CQL
checkpoints written before these actors (a state-dependent tanh-Gaussian) no longer load.
"""

from __future__ import annotations

from torchrl_maple.algorithms import MODEL_FREE, Algorithm, get_algorithm, on_register
from torchrl_maple.deploy.spec import (
    PolicyCheckpoint,
    PolicyLoadError,
    PolicySpec,
    env_bounds,
    register_policy_reader,
    resolve_env_id,
    run_dataset,
    run_dir_of,
)


def _baseline_reader(state: dict, path: str, env_id: str | None) -> PolicyCheckpoint:
    from torchrl_maple.baselines.losses import make_baseline
    from torchrl_maple.baselines.trainer import GroupedLoss

    kind = state["kind"]
    run_dir = run_dir_of(path)
    env = resolve_env_id(state, run_dir, env_id, path)
    obs_dim, act_dim, low, high = env_bounds(env)
    baseline = make_baseline(kind, obs_dim, act_dim, action_bounds=(min(low), max(high)))
    try:
        GroupedLoss(baseline).load_state_dict(state["loss"])
    except (RuntimeError, KeyError, ValueError) as err:
        raise PolicyLoadError(
            f"checkpoint {path!r} ({kind}) does not fit {kind}'s default networks for {env} "
            f"(observation {obs_dim}, action {act_dim}); was it trained on another env or with "
            f"other widths? {err}"
        ) from None
    hidden = baseline.hparams.get("actor_hidden", baseline.hparams.get("hidden"))
    spec = PolicySpec(
        algo=kind,
        observation_dim=obs_dim,
        action_dim=act_dim,
        actor_hidden=list(hidden),
        action_low=low,
        action_high=high,
        env_id=env,
        extra={
            "actor": get_algorithm(kind).actor,  # the registry's entry
            "dataset": run_dataset(state, run_dir),
            "epoch": state.get("epoch"),
        },
    )
    return PolicyCheckpoint(spec, {}, None, path, run_dir, actor=baseline.policy.eval())


def _register_reader(algorithm: Algorithm) -> None:
    """Every model-free algorithm of the registry, built in or registered later, is read here."""
    if algorithm.kind == MODEL_FREE:
        register_policy_reader(algorithm.name, _baseline_reader)


on_register(_register_reader)
