"""Vectorised ensembles of MLPs (MAPLE paper Sec. 4.3, App. B.2: an ensemble of m dynamics models).

Every member's weights are stacked, ``W: [E, in, out]``, ``b: [E, 1, out]``, so one layer of all
members is a single ``torch.baddbmm(b, x, W)`` over ``x: [E, B, in]`` -- no Python loop over
members. An input ``[B, in]`` is shared by every member (the first layer uses one dense matmul).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F


class EnsembleLinear(nn.Module):
    """``y_e = x_e W_e + b_e`` for every member ``e`` at once.

    Args:
        in_features: input width.
        out_features: output width.
        num_members: ensemble size ``E`` (>= 1).

    Examples:
        >>> layer = EnsembleLinear(3, 4, num_members=5)
        >>> layer(torch.zeros(8, 3)).shape
        torch.Size([5, 8, 4])
    """

    def __init__(self, in_features: int, out_features: int, num_members: int):
        super().__init__()
        if num_members < 1:
            raise ValueError(f"num_members must be >= 1, got {num_members}")
        self.in_features, self.out_features, self.num_members = (
            in_features,
            out_features,
            num_members,
        )
        self.weight = nn.Parameter(torch.empty(num_members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(num_members, 1, out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Truncated normal with std 1 / (2 sqrt(in)), as the MOPO/MAPLE TF code initialises.
        std = 1.0 / (2.0 * math.sqrt(self.in_features))
        nn.init.trunc_normal_(self.weight, std=std, a=-2 * std, b=2 * std)
        nn.init.zeros_(self.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: ``[E, B, in]`` or ``[B, in]`` (shared) -> ``[E, B, out]``."""
        if x.shape[-1] != self.in_features:
            raise ValueError(
                f"EnsembleLinear expects {self.in_features} input features, got {tuple(x.shape)}"
            )
        if x.dim() == 2:
            # [B, in] @ [in, E*out] -> [B, E, out] -> [E, B, out]: one dense matmul
            w = self.weight.transpose(0, 1).reshape(self.in_features, -1)
            b = self.bias.transpose(0, 1).reshape(1, -1)
            y = torch.addmm(b, x, w).view(x.shape[0], self.num_members, self.out_features)
            return y.transpose(0, 1).contiguous()
        if x.dim() != 3 or x.shape[0] != self.num_members:
            raise ValueError(
                f"EnsembleLinear expects [B, {self.in_features}] or "
                f"[{self.num_members}, B, {self.in_features}], got {tuple(x.shape)}"
            )
        return torch.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"{self.in_features}, {self.out_features}, num_members={self.num_members}"


class EnsembleMLP(nn.Module):
    """``layers`` hidden ``EnsembleLinear`` of width ``hidden`` with SiLU, then a linear output.

    SiLU is applied in place when no gradient is recorded (rollouts), saving one ``[E, B, hidden]``
    temporary per layer.

    Args:
        in_features: input width.
        out_features: output width.
        num_members: ensemble size ``E``.
        hidden: hidden width (MAPLE: 200).
        layers: number of hidden layers (MAPLE: 4).

    Examples:
        >>> mlp = EnsembleMLP(5, 2, num_members=3, hidden=16, layers=2)
        >>> mlp(torch.zeros(3, 10, 5)).shape
        torch.Size([3, 10, 2])
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        *,
        num_members: int,
        hidden: int = 200,
        layers: int = 4,
    ):
        super().__init__()
        if layers < 1 or hidden < 1:
            raise ValueError(
                f"EnsembleMLP needs layers >= 1 and hidden >= 1, got {layers}, {hidden}"
            )
        widths = [in_features] + [hidden] * layers
        self.hidden_layers = nn.ModuleList(
            EnsembleLinear(a, b, num_members) for a, b in zip(widths[:-1], widths[1:])
        )
        self.output_layer = EnsembleLinear(hidden, out_features, num_members)
        self.num_members = num_members

    @property
    def linear_layers(self) -> list[EnsembleLinear]:
        return [*self.hidden_layers, self.output_layer]

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The last hidden activation ``[E, B, hidden]``."""
        inplace = not torch.is_grad_enabled()
        for layer in self.hidden_layers:
            x = F.silu(layer(x), inplace=inplace)
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.output_layer(self.features(x))

    def flops_per_row(self) -> int:
        """Multiply-add FLOPs (2 per MAC) of one input row through all members."""
        macs = sum(lin.in_features * lin.out_features for lin in self.linear_layers)
        return 2 * macs * self.num_members
