"""Modules for MAPLE's bf16 mixed precision (see ``torchrl_maple.precision``, docs/speed.md).

:class:`Float32Linear` is the float32 output layer of the actor, the critics and the context
heads: under ``torch.autocast(dtype=bfloat16)`` the hidden layers run in bfloat16 while the
quantities whose precision matters (Q values, the Gaussian's mean and log-std, the context ``z``)
come out of a float32 product; it costs a ``[*, 256] x [256, <= 12]`` product.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from torchrl_maple.precision import autocast, check_precision, resolve_precision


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


class MixedPrecisionPolicy(TensorDictModuleBase):
    """Run ``policy`` under ``autocast(precision)`` and write its float outputs in float32.

    The imagined rollouts' policy (``phi_p`` + actor) then runs its hidden products in
    bfloat16 while every action and recurrent state it writes into the trajectory is float32,
    whatever its layers compute in. ``"fp32"`` returns the policy itself
    (:func:`mixed_precision_policy`).

    Examples:
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> net = TensorDictModule(nn.Linear(3, 2), in_keys=["observation"], out_keys=["action"])
        >>> policy = mixed_precision_policy(net, "bf16")
        >>> policy(TensorDict({"observation": torch.ones(4, 3)}, [4]))["action"].dtype
        torch.float32
    """

    def __init__(self, policy, precision: str):
        super().__init__()
        self.policy, self.precision = policy, check_precision(precision)
        self.in_keys = list(getattr(policy, "in_keys", []))
        self.out_keys = list(getattr(policy, "out_keys", []))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        with autocast(self.precision, tensordict.device or "cpu"):
            out = self.policy(tensordict)
        for key in self.out_keys or list(out.keys(True, True)):
            value = out.get(key, None)
            if isinstance(value, torch.Tensor) and value.dtype in (torch.bfloat16, torch.float16):
                out.set(key, value.float())
        return out


def mixed_precision_policy(policy, precision: str, device=None):
    """``policy`` wrapped in :class:`MixedPrecisionPolicy` for ``"bf16"`` (and for ``"auto"``
    unless it resolves to fp32 on ``device``); as is for ``"fp32"``."""
    if isinstance(policy, MixedPrecisionPolicy) or check_precision(precision) == "fp32":
        return policy
    if device is not None and resolve_precision(precision, device) == "fp32":
        return policy
    return MixedPrecisionPolicy(policy, precision)
