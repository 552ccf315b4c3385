"""The Gaussian NLL of MAPLE's dynamics ensemble (App. B.2.1; MOPO/PETS probabilistic ensembles).

Per member ``i`` and a bootstrap batch of ``B`` transitions with target ``y = [r, s' - s]``::

    L_i = mean_{b, d} [ (mu_i - y)^2 exp(-lv_i) + lv_i ]

summed over members, plus ``0.01 * (sum max_lv - sum min_lv)`` (pulls the soft log-variance
bounds together) and per-layer weight decay ``sum_l c_l * ||W_l||^2 / 2`` (TF's ``l2_loss``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from torchrl_maple import keys as K
from torchrl_maple.world_model.gaussian import GaussianEnsemble

LOGVAR_BOUND_COEF = 0.01


def dynamics_targets(tensordict: TensorDictBase, keys=None) -> torch.Tensor:
    """``[*, 1 + do]``: the reward, then ``s' - s``."""
    keys = keys or DynamicsLoss._AcceptedKeys()
    obs, next_obs = tensordict.get(keys.observation), tensordict.get(keys.next_observation)
    return torch.cat([tensordict.get(keys.reward).reshape(*obs.shape[:-1], 1), next_obs - obs], -1)


class DynamicsLoss(LossModule):
    """Gaussian NLL + log-variance bound terms + weight decay of a :class:`GaussianEnsemble`.

    The input tensordict has batch ``[E, B]`` (a bootstrap batch per member) or ``[B]`` (shared).

    Args:
        model: the ensemble.
        weight_decays: per linear layer (hidden..., output); default the reference values.

    Examples:
        >>> model = GaussianEnsemble(3, 1, num_members=2, hidden=8, layers=2)
        >>> td = TensorDict({"observation": torch.randn(2, 6, 3), "action": torch.randn(2, 6, 1),
        ...                  "next": {"observation": torch.randn(2, 6, 3),
        ...                           "reward": torch.randn(2, 6, 1)}}, [2, 6])
        >>> sorted(DynamicsLoss(model)(td).keys())
        ['loss_logvar_bounds', 'loss_nll', 'loss_weight_decay', 'mse']
    """

    @dataclass
    class _AcceptedKeys:
        observation: str = K.OBSERVATION
        action: str = K.ACTION
        next_observation: tuple = K.NEXT_OBSERVATION
        reward: tuple = K.NEXT_REWARD

    default_keys = _AcceptedKeys

    def __init__(self, model: GaussianEnsemble, *, weight_decays: list[float] | None = None):
        super().__init__()
        self.model = model
        decays = model.weight_decays() if weight_decays is None else list(weight_decays)
        if len(decays) != len(model.trunk.linear_layers):
            raise ValueError(
                f"weight_decays needs {len(model.trunk.linear_layers)} values "
                f"(one per linear layer), got {len(decays)}"
            )
        self.weight_decays = decays

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs, act = (
            tensordict.get(self.tensor_keys.observation),
            tensordict.get(self.tensor_keys.action),
        )
        target = dynamics_targets(tensordict, self.tensor_keys)
        mean, logvar = self.model(obs, act)  # [E, B, 1 + do]
        nll, mse = gaussian_nll(mean, logvar, target)
        m = self.model
        bounds = LOGVAR_BOUND_COEF * (m.max_logvar.sum() - m.min_logvar.sum())
        decay = sum(
            c * 0.5 * layer.weight.pow(2).sum()
            for c, layer in zip(self.weight_decays, m.trunk.linear_layers)
        )
        return TensorDict(
            {
                "loss_nll": nll.sum(),
                "loss_logvar_bounds": bounds,
                "loss_weight_decay": decay,
                "mse": mse.detach(),
            },
            [],
        )


def gaussian_nll(
    mean: torch.Tensor, logvar: torch.Tensor, target: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-member NLL (without constants) and MSE, ``[E]`` each; ``target [E | -, B, D]``."""
    sq = (mean - target).pow(2)
    nll = (sq * torch.exp(-logvar) + logvar).mean(dim=(-2, -1))
    return nll, sq.mean(dim=(-2, -1))
