"""The tiny Pendulum MAPLE/MOPO parts that the trainer, deployment and reliability tests share,
and a batch of random transitions for the baselines' loss tests."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from torchrl_maple import keys as K
from torchrl_maple.envs import make_model_env
from torchrl_maple.objectives import make_maple_loss


def tiny_loss_and_env(dataset, model, *, context: bool = True, penalty_coef: float = 0.0):
    """A Pendulum loss (GRU 8 -> context 4, MLPs of 16; ``context=False``: MOPO) and its model
    env of 20 start states, no termination."""
    loss = make_maple_loss(
        3,
        1,
        context=context,
        hidden_size=8,
        context_dim=4,
        actor_hidden=(16,),
        critic_hidden=(16,),
        action_low=-2.0,
        action_high=2.0,
    )
    env = make_model_env(
        model,
        dataset,
        batch_size=20,
        recurrent_states=loss.recurrent_states,
        termination="none",
        penalty_coef=penalty_coef,
    )
    return loss, env


def random_transitions(n: int, obs_dim: int, act_dim: int, generator, max_action: float = 1.0):
    """``n`` random transitions (actions uniform in ``[-max_action, max_action]``, nothing done)."""
    return TensorDict(
        {
            K.OBSERVATION: torch.randn(n, obs_dim, generator=generator),
            K.ACTION: (torch.rand(n, act_dim, generator=generator) * 2 - 1) * max_action,
            "next": {
                "observation": torch.randn(n, obs_dim, generator=generator),
                "reward": torch.randn(n, 1, generator=generator),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )
