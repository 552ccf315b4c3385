"""Actors and critics of the model-free baselines (IQL, CQL, TD3+BC, BC), as TorchRL modules.

The networks follow CORL's MuJoCo implementations (Tarasov et al. 2022), whose defaults the
baselines use: ReLU MLPs of 256 units and state normalisation by the dataset's mean and std
(``std + 1e-3``). The normaliser is the first layer of every network, so that the trained
policy reads raw observations and is deployed in the real env as it is (the same evaluation
as MAPLE, :func:`~torchrl_maple.evaluation.evaluate_policy`).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhModule, TanhNormal, ValueOperator

from torchrl_maple import keys as K

OBS_STD_EPS = 1e-3
"""CORL's ``compute_mean_std(..., eps=1e-3)``."""


class ObservationNormalizer(nn.Module):
    """``(s - mean) / (std + 1e-3)`` with the dataset's statistics (buffers, saved with the net)."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, eps: float = OBS_STD_EPS):
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32).clone())
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32).clone() + eps)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.mean) / self.std


class _StateNet(nn.Module):
    def __init__(self, normalizer: nn.Module, mlp: nn.Module):
        super().__init__()
        self.normalizer, self.mlp = normalizer, mlp

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.normalizer(obs))


class _StateActionNet(_StateNet):
    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([self.normalizer(obs), action], -1))


def _normalizer(obs_dim: int, obs_mean, obs_std) -> ObservationNormalizer:
    mean = torch.zeros(obs_dim) if obs_mean is None else obs_mean
    std = torch.ones(obs_dim) - OBS_STD_EPS if obs_std is None else obs_std
    return ObservationNormalizer(mean, std)


def action_spec(action_dim: int, low: float, high: float) -> Bounded:
    return Bounded(low, high, shape=(action_dim,))


def _relu_mlp(in_features: int, out_features: int, hidden: Sequence[int]) -> MLP:
    """TorchRL's ``MLP`` with ReLU between the layers, as CORL's networks have (``MLP``'s own
    default activation is ``nn.Tanh``)."""
    return MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=list(hidden),
        activation_class=nn.ReLU,
    )


def make_stochastic_actor(
    obs_dim: int,
    action_dim: int,
    *,
    hidden: Sequence[int] = (256, 256),
    action_low: float = -1.0,
    action_high: float = 1.0,
    obs_mean: torch.Tensor | None = None,
    obs_std: torch.Tensor | None = None,
) -> ProbabilisticActor:
    """A tanh-Gaussian policy ``pi(a | s)`` (IQL, CQL); deterministic mode is ``tanh(mean)``."""
    mlp = _relu_mlp(obs_dim, 2 * action_dim, hidden)
    net = nn.Sequential(
        _StateNet(_normalizer(obs_dim, obs_mean, obs_std), mlp), NormalParamExtractor()
    )
    module = TensorDictModule(net, in_keys=[K.OBSERVATION], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec(action_dim, action_low, action_high),
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_low, "high": action_high},
        return_log_prob=False,
    )


def make_deterministic_actor(
    obs_dim: int,
    action_dim: int,
    *,
    hidden: Sequence[int] = (256, 256),
    action_low: float = -1.0,
    action_high: float = 1.0,
    obs_mean: torch.Tensor | None = None,
    obs_std: torch.Tensor | None = None,
) -> TensorDictSequential:
    """``a = max_action * tanh(MLP(s))`` (TD3+BC, BC): TorchRL's ``TanhModule`` over an MLP."""
    mlp = _relu_mlp(obs_dim, action_dim, hidden)
    net = TensorDictModule(
        _StateNet(_normalizer(obs_dim, obs_mean, obs_std), mlp),
        in_keys=[K.OBSERVATION],
        out_keys=["param"],
    )
    squash = TanhModule(
        in_keys=["param"],
        out_keys=[K.ACTION],
        spec=action_spec(action_dim, action_low, action_high),
    )
    return TensorDictSequential(net, squash)


def make_qvalue(
    obs_dim: int,
    action_dim: int,
    *,
    hidden: Sequence[int] = (256, 256),
    obs_mean: torch.Tensor | None = None,
    obs_std: torch.Tensor | None = None,
) -> ValueOperator:
    """``Q(s, a)`` writing ``state_action_value`` (the losses make their own copies of it)."""
    mlp = _relu_mlp(obs_dim + action_dim, 1, hidden)
    net = _StateActionNet(_normalizer(obs_dim, obs_mean, obs_std), mlp)
    return ValueOperator(net, in_keys=[K.OBSERVATION, K.ACTION])


def make_value(
    obs_dim: int,
    *,
    hidden: Sequence[int] = (256, 256),
    obs_mean: torch.Tensor | None = None,
    obs_std: torch.Tensor | None = None,
) -> ValueOperator:
    """``V(s)`` writing ``state_value`` (IQL's expectile value)."""
    mlp = _relu_mlp(obs_dim, 1, hidden)
    net = _StateNet(_normalizer(obs_dim, obs_mean, obs_std), mlp)
    return ValueOperator(net, in_keys=[K.OBSERVATION], out_keys=["state_value"])
