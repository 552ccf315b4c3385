"""Modules for MAPLE's bf16 mixed precision (see ``torchrl_maple.precision``, docs/speed.md).

:class:`Float32Linear` is the float32 output layer of the actor, the critics and the context
heads: under ``torch.autocast(dtype=bfloat16)`` the hidden layers run in bfloat16 while the
quantities whose precision matters (Q values, the Gaussian's mean and log-std, the context ``z``)
come out of a float32 product; it costs a ``[*, 256] x [256, <= 12]`` product.
"""

from __future__ import annotations

import torch
from torch import nn


class Float32Linear(nn.Linear):
    """``nn.Linear`` that always computes in float32 (autocast disabled, input cast up).

    Examples:
        >>> layer = Float32Linear(4, 2)
        >>> with torch.autocast("cpu", dtype=torch.bfloat16):
        ...     layer(torch.ones(3, 4, dtype=torch.bfloat16)).dtype
        torch.float32
    """

    @classmethod
    def from_linear(cls, linear: nn.Linear) -> Float32Linear:
        """The same weights (shared, not copied) as a ``Float32Linear``."""
        layer = cls.__new__(cls)
        nn.Module.__init__(layer)
        layer.in_features, layer.out_features = linear.in_features, linear.out_features
        layer.weight, layer.bias = linear.weight, linear.bias
        return layer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, enabled=False):
            return nn.functional.linear(x.float(), self.weight, self.bias)
