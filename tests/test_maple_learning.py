"""MAPLE learns: offline random InvertedPendulum-v5 data -> a deployed policy far above it.

The whole pipeline at a tiny scale: random behaviour data (mean return ~5), an ensemble of 7
models (5 elites), imagined H = 10 segments with the penalty and the task's termination rule,
sequence SAC with both GRUs, deployment in the real MuJoCo env (deterministic, hidden state and
previous action zero at reset). ~70 s on 2 shared cores.
"""

from __future__ import annotations

import torch

from torchrl_maple.data import collect_dataset
from torchrl_maple.envs import make_model_env, register_termination
from torchrl_maple.evaluation import evaluate, gym_env_factory, make_eval_env
from torchrl_maple.objectives import make_maple_loss
from torchrl_maple.trainers import Evaluation, HiddenStateRefresh, MapleConfig, MapleTrainer
from torchrl_maple.world_model import train_world_model


def inverted_pendulum_termination(obs, act, next_obs):
    """Gymnasium's InvertedPendulum-v5 rule: done unless finite and |angle| <= 0.2."""
    return ~(torch.isfinite(next_obs).all(-1) & (next_obs[..., 1].abs() <= 0.2))


def test_maple_beats_behaviour_and_initial_policy():
    register_termination("invertedpendulum", inverted_pendulum_termination, overwrite=True)
    dataset = collect_dataset("InvertedPendulum-v5", 5000, seed=0, progress=False)
    behaviour = dataset.stats.return_mean
    model, _ = train_world_model(
        dataset,
        num_members=7,
        num_elites=5,
        hidden=64,
        layers=3,
        max_epochs=30,
        progress=False,
        seed=0,
    )
    torch.manual_seed(0)
    loss = make_maple_loss(
        4,
        1,
        hidden_size=32,
        context_dim=8,
        actor_hidden=(64, 64),
        critic_hidden=(64, 64),
        action_low=-3.0,
        action_high=3.0,
    )
    env = make_model_env(
        model,
        dataset,
        batch_size=1000,
        recurrent_states=loss.recurrent_states,
        termination="invertedpendulum",
        penalty_coef=0.25,
        penalty_clip=40.0,
    )
    config = MapleConfig(
        horizon=10,
        rollout_batch_size=1000,
        model_pool_size=5000,
        batch_size=32,
        steps_per_epoch=200,
        epochs=8,
    )
    trainer = MapleTrainer(
        dataset,
        env,
        loss,
        config,
        progress=False,
        hooks=[
            HiddenStateRefresh(4),
            Evaluation(gym_env_factory("InvertedPendulum-v5", num_envs=5), episodes=5, every=8),
        ],
    )
    deploy = make_eval_env(gym_env_factory("InvertedPendulum-v5"), loss.policy_recurrent_states)
    initial = evaluate(trainer.policy, deploy, 5, seed=10_000)["return"]
    summary = trainer.train()
    final = summary["last_return"]
    assert summary["epochs"] == 8
    assert final > 40.0, (behaviour, initial, final)
    assert final > 4 * behaviour and final > initial + 20, (behaviour, initial, final)
