"""TorchRL transforms for deploying MAPLE's adaptable policy in a real env.

The context extractor reads ``(s_t, a_{t-1})`` (paper Sec. 4.2): :class:`PrevAction` keeps the
previous action in the tensordict, zero at reset, the way ``InitTracker`` keeps ``is_init`` and
``TensorDictPrimer`` the recurrent state. TorchRL has no such transform.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from torchrl_maple import keys as K


class PrevAction(Transform):
    """Write ``prev_action``: zeros at reset, then ``("next", "prev_action") = action``.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), PrevAction())
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> bool((td["prev_action"][1:] == td["action"][:-1]).all())
        True
    """

    def __init__(self, action_key=K.ACTION, out_key=K.PREV_ACTION):
        super().__init__(in_keys=[], out_keys=[out_key])
        self.action_key, self.out_key = action_key, out_key

    def _action_spec(self):
        return self.parent.full_action_spec[self.action_key]

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        spec = self._action_spec()
        zeros = torch.zeros(spec.shape, dtype=spec.dtype, device=spec.device)
        _reset = tensordict.get("_reset", None) if tensordict is not None else None
        if _reset is not None and self.out_key in tensordict.keys() and not _reset.all():
            keep = _reset.reshape(*_reset.shape[: zeros.ndim - 1], -1).any(-1, keepdim=True)
            zeros = torch.where(keep, zeros, tensordict.get(self.out_key))
        tensordict_reset.set(self.out_key, zeros)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        next_tensordict.set(self.out_key, tensordict.get(self.action_key).clone())
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        spec = self._action_spec()
        observation_spec[self.out_key] = Unbounded(
            shape=spec.shape, dtype=spec.dtype, device=spec.device
        )
        return observation_spec
