"""The SAC critics ``Q_1, Q_2`` as one batched network (MAPLE's critics, paper App. B.1).

TorchRL's ``SACLoss`` evaluates its ``N`` critics with ``torch.func.vmap`` over their stacked
parameters. On CPU that vmapped MLP pays for its layout: each layer becomes a matmul, a separate
broadcast bias add and copies to contiguous memory, and the ReLUs run on strided tensors (the
profile in docs/speed.md). :class:`BatchedQValue` computes the same function directly from the
stacked parameters: the first layer of all critics as one ``addmm`` on the shared input
``[M, in] x [in, N * out]``, every other layer as one ``baddbmm`` ``[N, M, in] x [N, in, out]``
with the bias fused. :func:`install_batched_critics` puts it in a ``SACLoss`` in place of its
vmapped critic call (``_vmap_qnetworkN0``: ``(tensordict, stacked params) -> tensordict [N,
*batch]``); critics that are not a plain MLP of ``nn.Linear`` and elementwise activations keep the
vmap.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn

from torchrl_maple.modules.mixed_precision import Float32Linear


class BatchedQValue:
    """``(tensordict, params [N]) -> TensorDict [N, *batch]`` with the ``N`` critics' values.

    Args:
        qvalue_network: the critic template (``ValueOperator`` of a torchrl ``MLP``: linear
            layers with elementwise activations in between).

    Examples:
        >>> from torchrl_maple.modules import make_critic
        >>> from tensordict.nn import TensorDictParams
        >>> q = make_critic(3, 1, context_dim=None)
        >>> params = TensorDict.from_module(q).expand(2).clone()
        >>> td = TensorDict({"observation": torch.randn(5, 3), "action": torch.randn(5, 1)}, [5])
        >>> BatchedQValue(q)(td, params)["state_action_value"].shape
        torch.Size([2, 5, 1])
    """

    def __init__(self, qvalue_network):
        if not supports_batched(qvalue_network):
            raise TypeError(
                "BatchedQValue needs a ValueOperator over an MLP of nn.Linear layers and "
                f"elementwise activations, got {qvalue_network}"
            )
        self.in_keys = list(qvalue_network.in_keys)
        self.out_key = qvalue_network.out_keys[0]
        self.layers = []  # (kind, parameter prefix or module)
        for name, layer in qvalue_network.module.named_children():
            if isinstance(layer, nn.Linear):
                self.layers.append(("linear", ("module", name), isinstance(layer, Float32Linear)))
            else:
                self.layers.append(("act", layer, False))

    def __call__(self, tensordict: TensorDictBase, params: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        x = torch.cat([tensordict.get(k) for k in self.in_keys], -1)
        x = x.reshape(-1, x.shape[-1])
        n = params.batch_size[0]
        h, shared = x, True
        for kind, ref, fp32 in self.layers:
            if kind == "act":
                h = ref(h)
                continue
            w, b = params.get((*ref, "weight")), params.get((*ref, "bias"))
            h = _batched_linear(h, w, b, shared, fp32)
            shared = False
        if shared:  # no linear layer: cannot happen for a supported network
            raise RuntimeError("BatchedQValue: the critic has no linear layer")
        q = h.reshape(n, *batch, h.shape[-1])
        return TensorDict({self.out_key: q}, [n, *batch], device=tensordict.device)


def _batched_linear(h, w, b, shared: bool, fp32: bool) -> torch.Tensor:
    """``h [M, in]`` (shared) or ``[N, M, in]``, ``w [N, out, in]``, ``b [N, out]`` ->
    ``[N, M, out]``; ``fp32``: the product in float32 with autocast off."""
    n, out, _ = w.shape
    ctx = torch.autocast(h.device.type, enabled=False) if fp32 else _nullcontext()
    with ctx:
        if fp32:
            h = h.float()
        if shared:  # the shared input seen by every critic (a stride-0 view, not a copy)
            h = h.unsqueeze(0).expand(n, *h.shape)
        return torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def supports_batched(qvalue_network) -> bool:
    """Whether the critic is a ``ValueOperator``-style module over a plain MLP."""
    module = getattr(qvalue_network, "module", None)
    if not isinstance(module, nn.Sequential) or len(getattr(qvalue_network, "out_keys", [])) != 1:
        return False
    layers = list(module.children())
    elementwise = (nn.ReLU, nn.Tanh, nn.SiLU, nn.ELU, nn.LeakyReLU, nn.Identity)
    return bool(layers) and all(isinstance(m, (nn.Linear, *elementwise)) for m in layers)


def install_batched_critics(sac_loss) -> bool:
    """Replace ``sac_loss``'s vmapped critic call by :class:`BatchedQValue` when the critic
    supports it; returns whether it did (the SAC maths are unchanged)."""
    if not supports_batched(sac_loss.qvalue_network):
        return False
    sac_loss._vmap_qnetworkN0 = BatchedQValue(sac_loss.qvalue_network)
    return True
