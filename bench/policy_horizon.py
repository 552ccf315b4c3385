"""How long does a deployed policy hold the data's behaviour in the real env? (a diagnostic)

MAPLE and MOPO train their policy on short model rollouts (paper App. B: H = 10 steps for
MAPLE-20) started from offline states; the real evaluation is one 1,000-step episode from the
env's reset state. A policy that acts well for H steps from the data's states but cannot sustain
it, or cannot start from rest, scores near zero in the evaluation although its imagined rewards
look like the data's. This script measures both in the real MuJoCo env:

- from ``--starts`` offline states (the env set to the state of each observation, root x = 0),
  the mean real reward per step over each horizon in ``--horizons``, beside the data's;
- the same from the same states in the world model (its elites' mean, the task's termination
  rule): does the model foresee what the real env does?
- from the reset state, one episode's real rewards against the world model's elite-mean
  prediction of them, the penalty ``U`` and the next-state error on the policy's own states;
- one step from ``--one-step`` offline states, with the policy's action and with the data's:
  the real reward against the model's, and whether ``lambda * U`` covers the model's reward
  error there. That is MOPO's condition (Yu et al. 2020, Sec. 4: an admissible error
  estimator) for the penalized model return to be a lower bound of the real one, which MAPLE's
  penalty (paper Alg. 1) inherits.

    python bench/policy_horizon.py RUN_DIR [--world-model FILE] [--horizons 10 30 100]
        [--trace 0 10 20 30 50 100 200] [--one-step 1000]

Works for the MuJoCo locomotion tasks whose observation is ``qpos[1:]`` then ``qvel``
(HalfCheetah, Hopper, Walker2d v5; Hopper's and Walker2d's clipped ``qvel`` is set as observed).
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from torchrl_maple import load_policy
from torchrl_maple.data import read_d4rl
from torchrl_maple.envs.termination import get_termination
from torchrl_maple.io import to_strict_json
from torchrl_maple.world_model.file_format import load_world_model


def set_state_from_observation(env, observation: np.ndarray) -> np.ndarray:
    """Put the MuJoCo env in the state of ``observation`` (``qpos[1:]`` then ``qvel``, root x = 0)
    and return the env's observation of it."""
    model = env.unwrapped.model
    if observation.shape != (model.nq - 1 + model.nv,):
        raise ValueError(
            f"an observation of shape {observation.shape} is not qpos[1:] + qvel of "
            f"{env.spec.id if env.spec else env} (nq={model.nq}, nv={model.nv}); this diagnostic "
            "supports the MuJoCo locomotion tasks (HalfCheetah, Hopper, Walker2d v5)"
        )
    env.reset(seed=0)
    qpos = np.concatenate([[0.0], observation[: model.nq - 1]])
    env.unwrapped.set_state(qpos, observation[model.nq - 1 :])
    return env.unwrapped._get_obs()


def predict(model, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The elites' mean prediction ``[N, 1 + do]`` (reward, then ``s' - s``) and the penalty
    ``U [N]``: the max over all members of the norm of the predicted std (MOPO's, MAPLE's)."""
    with torch.no_grad():
        mean, logvar = model(obs, action)
    return mean[model.elites].mean(0), logvar.exp().sqrt().norm(dim=-1).max(0).values


def from_data_states(policy, env, observations: np.ndarray, horizons: list[int]) -> list[dict]:
    """Mean real reward per step over each of ``horizons`` steps from each offline observation.

    One rollout of ``max(horizons)`` steps per start serves every horizon: the policy acts
    deterministically, so a shorter horizon's rollout is the longer one's prefix."""
    longest = max(horizons)
    rewards = np.zeros((len(observations), longest))
    lengths = np.full(len(observations), longest)
    for i, start in enumerate(observations):
        obs = set_state_from_observation(env, start)
        policy.reset()
        for t in range(longest):
            obs, rewards[i, t], terminated, _, _ = env.step(policy.act(obs))
            if terminated:
                lengths[i] = t + 1
                break
    return horizon_stats(rewards, lengths, horizons)


def horizon_stats(rewards: np.ndarray, lengths: np.ndarray, horizons: list[int]) -> list[dict]:
    """Per horizon: the mean (min, max) reward per step over the first ``min(length, horizon)``
    steps of each rollout (``rewards [starts, steps]``), and the fraction that lasted it."""
    totals = np.cumsum(rewards, axis=1)
    out = []
    for horizon in horizons:
        steps = np.minimum(lengths, horizon)
        per_step = totals[np.arange(len(rewards)), steps - 1] / steps
        out.append(
            {
                "horizon": horizon,
                "reward_per_step": float(per_step.mean()),
                "reward_per_step_min": float(per_step.min()),
                "reward_per_step_max": float(per_step.max()),
                "survived_fraction": float((steps == horizon).mean()),
            }
        )
    return out


def model_from_data_states(
    policy, model, termination, observations: np.ndarray, horizons: list[int]
) -> list[dict]:
    """:func:`from_data_states` in the world model instead of the real env: the same policy
    from the same offline observations, each step the elites' mean prediction (the nominal
    model, no sampling), stopped by the task's termination rule. Beside the real numbers it
    says whether the model foresees the policy losing the data's behaviour. Each horizon also
    has ``penalty_per_step``, the mean penalty ``U`` over the same steps (the policy is trained
    on ``reward - lambda * U``)."""
    longest = max(horizons)
    rewards = np.zeros((len(observations), longest))
    penalties = np.zeros((len(observations), longest))
    lengths = np.full(len(observations), longest)
    for i, start in enumerate(observations):
        obs = torch.as_tensor(start, dtype=torch.float32)[None]
        policy.reset()
        for t in range(longest):
            action = torch.as_tensor(policy.act(obs[0].numpy()), dtype=torch.float32)[None]
            elite, penalty = predict(model, obs, action)
            next_obs = obs + elite[:, 1:]
            rewards[i, t] = float(elite[0, 0])
            penalties[i, t] = float(penalty[0])
            done = bool(termination(obs, action, next_obs)[0, 0])
            obs = next_obs
            if done:
                lengths[i] = t + 1
                break
    out = horizon_stats(rewards, lengths, horizons)
    for row, penalty in zip(out, horizon_stats(penalties, lengths, horizons)):
        row["penalty_per_step"] = penalty["reward_per_step"]
    return out


TRACE_STEPS = (0, 10, 20, 30, 50, 100, 200)
"""Steps of the reset episode that ``--trace`` reports one by one, by default."""


def model_gap_from_reset(policy, env, model, trace_steps=TRACE_STEPS) -> dict:
    """One deterministic episode from reset: real vs the model's predicted rewards on it, and
    at each of ``trace_steps`` (those the episode reaches) the step's real and predicted reward,
    penalty ``U`` and next-state error."""
    obs, _ = env.reset(seed=0)
    policy.reset()
    rows = []
    for _ in range(1000):
        action = policy.act(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rows.append((obs, action, reward, next_obs))
        obs = next_obs
        if terminated or truncated:
            break
    o, a, r, n = (torch.as_tensor(np.array(x), dtype=torch.float32) for x in zip(*rows))
    elite, penalty = predict(model, o, a)
    next_error = (o + elite[:, 1:] - n).pow(2).mean(-1)
    model_reward = elite[:, 0]
    trace = [
        {
            "step": t,
            "real_reward": float(r[t]),
            "model_reward": float(model_reward[t]),
            "penalty": float(penalty[t]),
            "next_obs_mse": float(next_error[t]),
        }
        for t in sorted(set(trace_steps))
        if 0 <= t < len(rows)
    ]
    return {
        "steps": len(rows),
        "real_return": float(r.sum()),
        "real_reward_per_step": float(r.mean()),
        "model_reward_per_step": float(model_reward.mean()),
        "penalty_mean": float(penalty.mean()),
        "penalty_max": float(penalty.max()),
        "next_obs_mse_mean": float(next_error.mean()),
        "trace": trace,
    }


def one_step_gap(policy, env, model, observations, data_actions, penalty_coef: float) -> dict:
    """One real step and one model step from each offline observation, with the policy's
    (deterministic, fresh recurrent state) action and with the data's action.

    For each: the mean real reward, the model's elite-mean reward, their mean difference
    (model minus real: > 0 is optimism the policy can exploit), the mean absolute reward error,
    the mean penalty ``U`` (max over members of the std's norm, as :func:`model_gap_from_reset`),
    the mean penalized model reward ``r_hat - lambda * U``, the fraction of states where
    ``lambda * U >= |r_hat - r|`` (the penalty covers the error) and the next-state error."""
    out = {"starts": len(observations), "penalty_coef": float(penalty_coef)}
    for name, choose in (
        ("policy_action", None),
        ("data_action", data_actions),
    ):
        rows = []
        for i, start in enumerate(observations):
            obs = set_state_from_observation(env, start)
            if choose is None:
                policy.reset()
                action = policy.act(obs)
            else:
                action = choose[i]
            next_obs, reward, *_ = env.step(action)
            rows.append((obs, action, reward, next_obs))
        o, a, r, n = (torch.as_tensor(np.array(x), dtype=torch.float32) for x in zip(*rows))
        elite, penalty = predict(model, o, a)
        model_reward = elite[:, 0]
        error = model_reward - r
        out[name] = {
            "real_reward": float(r.mean()),
            "model_reward": float(model_reward.mean()),
            "model_minus_real": float(error.mean()),
            "abs_reward_error": float(error.abs().mean()),
            "penalty": float(penalty.mean()),
            "penalized_model_reward": float((model_reward - penalty_coef * penalty).mean()),
            "penalty_covers_error_fraction": float(
                (penalty_coef * penalty >= error.abs()).float().mean()
            ),
            "next_obs_mse": float((o + elite[:, 1:] - n).pow(2).mean()),
        }
    return out


def run_penalty_coef(run_dir: Path) -> float | None:
    """``lambda`` of a finished MAPLE/MOPO run, from its ``summary.json`` (None if absent)."""
    summary = Path(run_dir) / "summary.json"
    if not summary.is_file():
        return None
    return json.loads(summary.read_text()).get("penalty_coef")


def run_world_model(run_dir, given=None, configured=None) -> str | None:
    """The world model to judge a run's policy with: ``given`` (``--world-model``), else the one
    the run was configured with (``world_model.path``), else the one it trained and wrote into
    its own folder (``RUN_DIR/world_model.pt``); ``None`` when there is none."""
    if given or configured:
        return str(given or configured)
    own = Path(run_dir) / "world_model.pt"
    return str(own) if own.is_file() else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--world-model", default=None, help="default: the run's own")
    parser.add_argument("--horizons", type=int, nargs="+", default=[10, 30, 100])
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--trace",
        type=int,
        nargs="*",
        default=list(TRACE_STEPS),
        help="steps of the reset episode reported one by one",
    )
    parser.add_argument(
        "--one-step", type=int, default=1000, help="offline states of the one-step gap (0: off)"
    )
    parser.add_argument(
        "--penalty-coef", type=float, default=None, help="lambda; default: the run's summary.json"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.run_dir)
    configured = policy.spec.extra.get("world_model")
    model_path = run_world_model(args.run_dir, args.world_model, configured)
    penalty_coef = args.penalty_coef
    if penalty_coef is None:
        penalty_coef = run_penalty_coef(args.run_dir)
    if model_path and args.one_step > 0 and penalty_coef is None:
        parser.error(
            f"{args.run_dir} has no summary.json with penalty_coef: pass --penalty-coef LAMBDA "
            "(or --one-step 0)"
        )
    dataset = read_d4rl(policy.spec.extra["dataset"], env_id=policy.spec.env_id)
    env = gym.make(policy.spec.env_id)
    generator = torch.Generator().manual_seed(args.seed)
    rows = torch.randint(len(dataset), (args.starts,), generator=generator)
    observations = dataset.data["observation"][rows].double().numpy()
    out = {
        "run_dir": str(Path(args.run_dir)),
        "data_reward_per_step": float(dataset.data["next", "reward"].mean()),
        "from_data_states": from_data_states(policy, env, observations, args.horizons),
    }
    if model_path:
        model = load_world_model(model_path, dataset)
        out["model_from_data_states"] = model_from_data_states(
            policy, model, get_termination(policy.spec.env_id), observations, args.horizons
        )
        out["from_reset"] = model_gap_from_reset(policy, env, model, args.trace)
        if args.one_step > 0:
            picks = torch.randint(len(dataset), (args.one_step,), generator=generator)
            out["one_step_from_data_states"] = one_step_gap(
                policy,
                env,
                model,
                dataset.data["observation"][picks].double().numpy(),
                dataset.data["action"][picks].double().numpy(),
                penalty_coef,
            )
    print(json.dumps(to_strict_json(out), indent=1))


if __name__ == "__main__":
    main()
