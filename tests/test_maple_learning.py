"""MAPLE learns: offline random InvertedPendulum-v5 data -> a deployed policy far above it.

The whole pipeline at a tiny scale: random behaviour data (mean return ~5), an ensemble of 7
models (5 elites), imagined H = 10 segments with the penalty and the task's termination rule,
sequence SAC with both GRUs, deployment in the real MuJoCo env (deterministic, hidden state and
previous action zero at reset). ~70 s on 2 shared cores.
"""

from __future__ import annotations

import torch

from torchrl_maple.data import collect_dataset
from torchrl_maple.envs import EnsembleModelEnv, register_termination
from torchrl_maple.evaluation import evaluate_policy
from torchrl_maple.modules import ContextExtractor, make_actor, make_critic
from torchrl_maple.objectives import SequenceSACLoss
from torchrl_maple.trainers import (
    Evaluation,
    HiddenStateRefresh,
    MapleConfig,
    MapleTrainer,
    UncertaintyPenalty,
)
from torchrl_maple.trainers.world_model import train_world_model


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
    env = EnsembleModelEnv(
        model,
        stats=dataset.stats,
        termination="invertedpendulum",
        penalty_coef=0.0,
        penalty_clip=None,
        action_bounds=(-3.0, 3.0),
    )
    torch.manual_seed(0)
    phi_p = ContextExtractor(4, 1, hidden_size=32, context_dim=8)
    phi_v = ContextExtractor(
        4, 1, hidden_size=32, context_dim=8, hidden_key="value_hidden", context_key="value_context"
    )
    loss = SequenceSACLoss(
        make_actor(4, 1, context_dim=8, hidden=(64, 64), action_low=-3.0, action_high=3.0),
        make_critic(4, 1, context_dim=8, hidden=(64, 64)),
        phi_p,
        phi_v,
        action_dim=1,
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
            UncertaintyPenalty(0.25, 40.0),
            HiddenStateRefresh(4),
            Evaluation("InvertedPendulum-v5", episodes=5, every=8),
        ],
    )
    initial = evaluate_policy(
        trainer.policy,
        "InvertedPendulum-v5",
        episodes=5,
        seed=10_000,
        hidden_shapes=trainer.policy_hidden_shapes,
    )["return"]
    summary = trainer.train()
    final = summary["last_return"]
    assert summary["epochs"] == 8
    assert final > 40.0, (behaviour, initial, final)
    assert final > 4 * behaviour and final > initial + 20, (behaviour, initial, final)
