"""MAPLE's context extractor (paper Sec. 4.2, App. B.2.3).

The environment-context extractor ``phi`` reads the history ``(s_t, a_{t-1})`` with a GRU and
embeds it in a small context ``z_t = tanh(W h_t)``; the adaptable policy ``pi(a | s, z)`` and the
critics ``Q(s, a, z)`` are conditioned on it. The recurrent state lives in the tensordict
(TorchRL's ``GRUModule``): ``is_init`` resets it in single-step mode, and in recurrent mode
(time as the last batch dim) the sequence starts from the stored state at ``[..., 0]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import GRUModule

from torchrl_maple import keys as K
from torchrl_maple.modules.mixed_precision import Float32Linear


class _Concat(nn.Module):
    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        return torch.cat(tensors, dim=-1)


class ContextExtractor(TensorDictSequential):
    """``concat(observation, prev_action) -> GRU(hidden) -> Linear(context_dim) -> tanh``.

    Args:
        observation_dim: size of ``observation``.
        action_dim: size of ``prev_action``.
        hidden_size: GRU width (paper: 128).
        context_dim: size of ``z`` (paper: 16, "not much larger than the state").
        hidden_key: where the recurrent state is kept (``[*batch, 1, hidden_size]``).
        context_key: where ``z`` is written.
        in_keys: the history read at each step.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> phi = ContextExtractor(3, 1)
        >>> td = TensorDict({"observation": torch.zeros(4, 5, 3),
        ...                  "prev_action": torch.zeros(4, 5, 1),
        ...                  "is_init": torch.ones(4, 5, 1, dtype=torch.bool),
        ...                  "policy_hidden": torch.zeros(4, 5, 1, 128)}, [4, 5])
        >>> from torchrl.modules import set_recurrent_mode
        >>> with set_recurrent_mode(True):
        ...     phi(td)["context"].shape
        torch.Size([4, 5, 16])
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        *,
        hidden_size: int = 128,
        context_dim: int = 16,
        hidden_key: str = K.POLICY_HIDDEN,
        context_key: str = K.CONTEXT,
        in_keys: Sequence[str] = (K.OBSERVATION, K.PREV_ACTION),
    ):
        input_key = f"_{context_key}_input"
        features_key = f"_{context_key}_features"
        concat = TensorDictModule(_Concat(), in_keys=list(in_keys), out_keys=[input_key])
        gru = GRUModule(
            input_size=observation_dim + action_dim,
            hidden_size=hidden_size,
            in_keys=[input_key, hidden_key],
            out_keys=[features_key, (K.NEXT, hidden_key)],
            recurrent_backend="pad",
        )
        head = TensorDictModule(
            nn.Sequential(Float32Linear(hidden_size, context_dim), nn.Tanh()),
            in_keys=[features_key],
            out_keys=[context_key],
        )
        super().__init__(concat, gru, head, selected_out_keys=[context_key, (K.NEXT, hidden_key)])
        self.gru_module = gru
        self.hidden_key = hidden_key
        self.context_key = context_key
        self.hidden_size = hidden_size
        self.context_dim = context_dim

    @property
    def hidden_shape(self) -> tuple[int, int]:
        """Shape of one recurrent state in the tensordict: ``(num_layers, hidden_size)``."""
        return (1, self.hidden_size)

    def make_tensordict_primer(self):
        """A primer transform that adds the zero recurrent state to an env's reset output."""
        return self.gru_module.make_tensordict_primer()
