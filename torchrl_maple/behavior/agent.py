"""SAC agents for the behaviour policies (Haarnoja et al., 2018), built from TorchRL parts.

D4RL's MuJoCo datasets were collected with SAC agents trained online; the snapshots of such an
agent's actor are the behaviour policies of the ``random``, ``medium`` and ``expert`` datasets.
The actor is a tanh-squashed Gaussian (``TanhNormal``), the critic a pair of Q MLPs run by
TorchRL's ``SACLoss`` under ``vmap``; targets are updated by ``SoftUpdate`` (Polyak averaging).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_maple import keys as K


def make_actor_net(obs_dim: int, act_dim: int, hidden: Sequence[int] = (256, 256)) -> nn.Module:
    """The actor's MLP: observation -> (loc, scale) of the pre-tanh Gaussian.

    This module alone is what a snapshot stores (its ``state_dict``, a few hundred KB).
    """
    mlp = MLP(
        in_features=obs_dim,
        out_features=2 * act_dim,
        num_cells=list(hidden),
        activation_class=nn.ReLU,
    )
    return nn.Sequential(mlp, NormalParamExtractor())


def make_actor(
    actor_net: nn.Module, action_low: torch.Tensor, action_high: torch.Tensor
) -> ProbabilisticActor:
    """Wrap ``actor_net`` into TorchRL's ``ProbabilisticActor`` with a ``TanhNormal`` head.

    Actions are squashed into ``[action_low, action_high]``; ``set_exploration_type`` picks
    sampling (``RANDOM``, as D4RL collected its data) or the mode (``DETERMINISTIC``).
    """
    module = TensorDictModule(actor_net, in_keys=[K.OBSERVATION], out_keys=["loc", "scale"])
    spec = Bounded(low=action_low, high=action_high, shape=action_low.shape)
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=[K.ACTION],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_low, "high": action_high},
        return_log_prob=False,
    )


def make_qvalue(obs_dim: int, act_dim: int, hidden: Sequence[int] = (256, 256)) -> ValueOperator:
    """Q(s, a): an MLP over the concatenated observation and action (``state_action_value``)."""
    mlp = MLP(
        in_features=obs_dim + act_dim,
        out_features=1,
        num_cells=list(hidden),
        activation_class=nn.ReLU,
    )
    return ValueOperator(mlp, in_keys=[K.OBSERVATION, K.ACTION])


def make_sac(
    obs_dim: int,
    act_dim: int,
    action_low: torch.Tensor,
    action_high: torch.Tensor,
    *,
    hidden: Sequence[int] = (256, 256),
    gamma: float = 0.99,
    tau: float = 0.005,
    lr: float = 3e-4,
) -> dict:
    """Build the SAC agent: actor, ``SACLoss`` (twin Q, learned alpha), target updater, optimizers.

    Returns a dict with ``actor_net``, ``actor``, ``loss``, ``updater`` and ``optimizers``
    (``actor``, ``critic``, ``alpha``). The target entropy is ``-act_dim`` (SAC's default).

    Examples:
        >>> agent = make_sac(3, 1, -2 * torch.ones(1), 2 * torch.ones(1), hidden=(32, 32))
        >>> sorted(agent["optimizers"])
        ['actor', 'alpha', 'critic']
    """
    actor_net = make_actor_net(obs_dim, act_dim, hidden)
    actor = make_actor(actor_net, action_low, action_high)
    loss = SACLoss(
        actor,
        make_qvalue(obs_dim, act_dim, hidden),
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=1.0,
        target_entropy=-float(act_dim),
        action_spec=actor.spec,
        delay_qvalue=True,
    )
    loss.make_value_estimator(gamma=gamma)
    updater = SoftUpdate(loss, tau=tau)
    optimizers = {
        "actor": _adam(loss.actor_network_params.flatten_keys().values(), lr),
        "critic": _adam(loss.qvalue_network_params.flatten_keys().values(), lr),
        "alpha": _adam([loss.log_alpha], lr),
    }
    return {
        "actor_net": actor_net,
        "actor": actor,
        "loss": loss,
        "updater": updater,
        "optimizers": optimizers,
    }


def sac_update(agent: dict, batch) -> dict[str, torch.Tensor]:
    """One SAC gradient step on ``batch`` (critic, actor, alpha), then the Polyak target update.

    Returns the detached losses (``loss_qvalue``, ``loss_actor``, ``loss_alpha``, ``alpha``).
    """
    out = agent["loss"](batch)
    total = out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]
    for opt in agent["optimizers"].values():
        opt.zero_grad(set_to_none=True)
    total.backward()
    for opt in agent["optimizers"].values():
        opt.step()
    agent["updater"].step()
    return {k: out[k].detach() for k in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha")}


def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused CPU/GPU kernel (one kernel for all parameters: ~2 ms less per update)."""
    return torch.optim.Adam(list(params), lr=lr, fused=True)
