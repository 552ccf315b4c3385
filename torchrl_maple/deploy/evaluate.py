"""Evaluate a deployed policy in the real env, original or with changed dynamics (paper Sec. 6).

The policy is deployed as in the paper: recurrent state and previous action zero at reset,
deterministic ``tanh(mean)`` actions, ``episodes`` episodes side by side. The score is the mean
undiscounted return and the D4RL normalized score of the env family; a perturbed env keeps its
family's reference returns (the paper's Table 5 normalises the changed envs the same way).
"""

from __future__ import annotations

from torchrl_maple.deploy.policy import DeployedPolicy
from torchrl_maple.envs.perturb import parse_perturbation, perturbation_name, register_perturbed_env
from torchrl_maple.evaluation import evaluate, gym_env_factory, make_eval_env
from torchrl_maple.io import to_strict_json


def evaluate_deployed(
    policy: DeployedPolicy,
    env_id: str | None = None,
    *,
    perturb=None,
    episodes: int = 10,
    seed: int = 0,
    max_steps: int | None = None,
    deterministic: bool = True,
) -> dict:
    """Deploy ``policy`` for ``episodes`` episodes of ``env_id`` (default: its training env).

    Args:
        perturb: a changed-dynamics spec (``"gravity:0.5"``, ``["mass:1.5", "friction:0.5"]``;
            :func:`~torchrl_maple.envs.perturb.parse_perturbation`), checked before any episode.
        seed: the ``episodes`` envs (side by side) are seeded ``seed, seed + 1, ...``.

    Returns:
        ``return``, ``return_std``, ``normalized_score`` (``None`` without D4RL references),
        ``episodes``, ``perturb`` (``{field: factor}``), ``env_id``, ``returns``, ``lengths``,
        ``seed``, ``algo``.
    """
    terms = parse_perturbation(perturb)
    env_id = env_id or policy.spec.env_id
    if env_id is None:
        raise ValueError("the policy does not know its env: pass env_id=...")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    hidden = {policy.hidden_key: policy.hidden_shape} if policy.hidden_key else {}
    factory = gym_env_factory(register_perturbed_env(env_id, terms), num_envs=episodes)
    env = make_eval_env(factory, hidden)
    try:
        out = evaluate(
            policy.module,
            env,
            episodes,
            seed=seed,
            max_steps=max_steps,
            deterministic=deterministic,
            env_id=env_id,
        )
    finally:
        env.close()
    out.update(
        episodes=episodes,
        perturb=terms,
        perturb_name=perturbation_name(terms),
        env_id=env_id,
        seed=seed,
        algo=policy.spec.algo,
        deterministic=deterministic,
    )
    return to_strict_json(out)
