"""SAC over segments for MAPLE's adaptable policy (paper Eq. (1), Algorithm 1, App. B).

MAPLE trains the policy and its critics on segments of ``H`` consecutive steps, each stored with
the recurrent state of both context extractors at its first step. The extractors
``phi_p`` (policy) and ``phi_v`` (critics) run *outside* TorchRL's ``SACLoss``, in recurrent mode
over ``[B, T + 1]`` from the stored start state:

* ``z_t`` for ``t < T`` reads ``(s_t, a_{t-1})``;
* the next-step context ``z'_t = z_{t+1}`` (shift by one) and one more GRU step reads
  ``(s'_{T-1}, a_{T-1})``; in a padded segment the first padded input is replaced by
  ``(s'_L, a_L)`` of its last valid step ``L``, so that step bootstraps from its real next state
  and never from padding.

``SACLoss`` then does the SAC maths with plain MLP actor/critic reading ``context`` and
``value_context``, its masked means over ``valid`` (``loss_mask_key``). The actor loss sees a
detached value context (it does not move ``phi_v``); the critic loss sees a detached policy context
(only its no-grad target reads it). Without extractors (MOPO) the same class is plain SAC.

The loss is a TorchRL :class:`~torchrl.objectives.LossModule` with declared keys
(``_AcceptedKeys``, ``set_keys``). It drives ``SACLoss`` through its public per-term methods
(``actor_loss``, ``qvalue_v2_loss``, ``alpha_loss``) because the two terms read *different*
tensordicts (each with the other's context detached), which ``SACLoss.forward`` cannot do.

``precision="bf16"`` (the default) runs the extractors, the actor and the critics under bf16
autocast: their hidden products in bfloat16, their output layers (context ``z``, the Gaussian's
mean and log-std, the Q values) in float32, so the log-probabilities, TD targets, squared errors
and every reduction are float32; the weights and Adam's state stay float32. The two critics
run as one batched network (:mod:`torchrl_maple.modules.twin_critic`) in both precisions.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import LossModule, SACLoss, SoftUpdate

from torchrl_maple import keys as K
from torchrl_maple.modules.actor_critic import VALUE_CONTEXT
from torchrl_maple.modules.context import ContextExtractor
from torchrl_maple.modules.twin_critic import install_batched_critics
from torchrl_maple.precision import (
    DEFAULT_PRECISION,
    autocast,
    check_precision,
    resolve_precision,
)
from torchrl_maple.ranges import check_interval


def sequence_contexts(extractor: ContextExtractor, steps: TensorDictBase, keys=None) -> tuple:
    """Contexts ``z [B, T, C]`` and next-step contexts ``z' [B, T, C]`` of segments ``[B, T]``.

    ``steps`` holds ``observation``, ``prev_action``, ``action``, ``("next", "observation")``,
    ``valid`` and the start state at ``extractor.hidden_key`` (``[B, T, 1, hidden]`` or
    ``[B, 1, hidden]``; only its first step is read). Gradients flow into the extractor.
    ``keys``: a loss's ``tensor_keys`` (default: the standard names).
    """
    if steps.ndim != 2:
        raise ValueError(f"segments must have batch dims [B, T], got {tuple(steps.shape)}")
    b, t = steps.shape
    keys = keys or SequenceSACLoss.default_keys()
    obs, prev = steps[keys.observation], steps[keys.prev_action]
    next_obs, action = steps[K.NEXT, keys.observation], steps[keys.action]
    valid = steps[keys.valid].reshape(b, t)
    # [B, T + 1]: current inputs, the first padded one replaced by the real next input
    keep = valid[:, 1:].unsqueeze(-1)
    obs_ext = torch.cat(
        [obs[:, :1], torch.where(keep, obs[:, 1:], next_obs[:, :-1]), next_obs[:, -1:]], 1
    )
    prev_ext = torch.cat(
        [prev[:, :1], torch.where(keep, prev[:, 1:], action[:, :-1]), action[:, -1:]], 1
    )
    hidden = steps[extractor.hidden_key]
    if hidden.ndim == 4:
        hidden = hidden[:, 0]
    if hidden.shape != (b, *extractor.hidden_shape):
        raise ValueError(
            f"{extractor.hidden_key!r} must be [B, 1, {extractor.hidden_size}] per segment, "
            f"got {tuple(hidden.shape)}"
        )
    td = TensorDict(
        {
            K.OBSERVATION: obs_ext,
            K.PREV_ACTION: prev_ext,
            extractor.hidden_key: hidden.detach().unsqueeze(1).expand(b, t + 1, *hidden.shape[1:]),
            K.IS_INIT: torch.zeros(b, t + 1, 1, dtype=torch.bool, device=obs.device),
        },
        batch_size=[b, t + 1],
    )
    with set_recurrent_mode(True):
        z = extractor(td)[extractor.context_key]
    return z[:, :-1], z[:, 1:]


def zero_padding(steps: TensorDictBase, keys) -> TensorDictBase:
    """``steps`` with the float inputs of padded (``~valid``) steps set to 0 (a shallow copy).

    Padded steps contribute nothing to the losses whatever they hold; under bf16 on CPU a
    non-finite value there could still reach a neighbouring row through the bfloat16 product of
    an odd-width input (its kernel pairs elements across the row end), so the bf16 path zeroes
    them first.
    """
    valid = steps[keys.valid].reshape(steps.shape)
    out = steps.clone(False)
    nxt = [(K.NEXT, keys.observation), (K.NEXT, keys.reward)]
    for key in (keys.observation, keys.action, keys.prev_action, *nxt):
        value = steps.get(key, None)
        if value is not None and value.is_floating_point():
            mask = valid.reshape(*valid.shape, *([1] * (value.dim() - valid.dim())))
            out.set(key, torch.where(mask, value, torch.zeros((), dtype=value.dtype)))
    return out


class ClippedTargetSACLoss(SACLoss):
    """TorchRL's ``SACLoss`` whose TD target ``r + gamma * (min Q' - alpha * log pi')`` is clamped
    to ``target_bounds`` (``None``: unclamped, exactly ``SACLoss``), as the MAPLE authors' code
    does (:func:`~torchrl_maple.objectives.target_bounds.q_target_bounds`). The bounds are plain
    floats, not buffers, so the state dict is ``SACLoss``'s."""

    target_bounds: tuple[float, float] | None = None

    def _compute_target_v2(self, tensordict) -> torch.Tensor:
        target = super()._compute_target_v2(tensordict)
        if self.target_bounds is None:
            return target
        return target.clamp(*self.target_bounds)


class SequenceSACLoss(LossModule):
    """SAC on ``[B, T]`` segments with recurrent context extractors run outside ``SACLoss``.

    Args:
        actor: a probabilistic actor reading ``context`` (if ``policy_context``) and
            ``observation`` (:func:`~torchrl_maple.modules.make_actor`).
        critic: one Q template reading ``value_context`` (if ``value_context``), ``observation``
            and ``action`` (:func:`~torchrl_maple.modules.make_critic`).
        policy_context, value_context: the two extractors ``phi_p``, ``phi_v``; both ``None`` for
            MOPO (plain SAC, segments of any length, often 1).
        action_dim: gives the target entropy ``-action_dim`` unless ``target_entropy`` is set.
        gamma: discount (paper: 0.99).
        alpha_init: initial entropy temperature (learned).
        loss_function: Q regression loss (``"l2"`` as the SAC baselines).
        precision: ``"bf16"`` (default) or ``"fp32"`` (see the module doc).
        q_target_bounds: ``(low, high)`` to clamp the TD target to (the MAPLE authors' code:
            :func:`~torchrl_maple.objectives.target_bounds.q_target_bounds`); ``None``
            (default) leaves it unclamped. ``set_q_target_bounds`` changes it later.

    The ``forward`` returns a TensorDict of scalar losses (``loss_actor``, ``loss_qvalue``,
    ``loss_alpha``, summing them and one backward trains every part) and detached diagnostics
    (``alpha``, ``entropy``, ``valid_fraction``). Build the MAPLE and MOPO set-ups with
    :func:`~torchrl_maple.objectives.make_maple_loss`.

    Examples:
        >>> from torchrl_maple.objectives import make_maple_loss
        >>> loss = make_maple_loss(3, 1, hidden_size=32, context_dim=4)
        >>> sorted(loss.parameter_groups())
        ['actor', 'alpha', 'critic']
        >>> loss.set_keys(valid="mask")
        >>> loss.tensor_keys.valid
        'mask'
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (``loss.set_keys(name=key)``).

        Attributes:
            observation: state ``s_t`` (default ``"observation"``).
            prev_action: ``a_{t-1}``, read by the context extractors (``"prev_action"``).
            action: ``a_t`` (``"action"``).
            valid: mask of real steps of a segment (``"valid"``).
            reward, done, terminated: read under ``"next"`` by the TD target.
        """

        observation: NestedKey = K.OBSERVATION
        prev_action: NestedKey = K.PREV_ACTION
        action: NestedKey = K.ACTION
        valid: NestedKey = K.VALID
        reward: NestedKey = K.REWARD
        done: NestedKey = K.DONE
        terminated: NestedKey = K.TERMINATED

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        actor: nn.Module,
        critic: nn.Module,
        policy_context: ContextExtractor | None = None,
        value_context: ContextExtractor | None = None,
        *,
        action_dim: int,
        gamma: float = 0.99,
        alpha_init: float = 1.0,
        target_entropy: float | None = None,
        loss_function: str = "l2",
        precision: str = DEFAULT_PRECISION,
        q_target_bounds: tuple[float, float] | None = None,
    ):
        super().__init__()
        _check_loss_args(policy_context, value_context, gamma)
        self.precision = check_precision(precision)
        self.policy_context, self.value_context = policy_context, value_context
        self.sac = ClippedTargetSACLoss(
            actor,
            critic,
            num_qvalue_nets=2,
            loss_function=loss_function,
            alpha_init=alpha_init,
            fixed_alpha=False,
            target_entropy=-float(action_dim) if target_entropy is None else target_entropy,
            delay_qvalue=True,
            scalar_output_mode="exclude",
        )
        self.sac.loss_mask_key = self.tensor_keys.valid
        install_batched_critics(self.sac)  # Q1, Q2 as one batched network (same maths)
        _ = self.sac.target_entropy  # materialise the lazy buffer: state_dicts match from the start
        self.sac.make_value_estimator(gamma=gamma)
        self.gamma = gamma
        self.set_q_target_bounds(q_target_bounds)

    @property
    def q_target_bounds(self) -> tuple[float, float] | None:
        """The interval the TD target is clamped to (``None``: not clamped)."""
        return self.sac.target_bounds

    def set_q_target_bounds(self, bounds: tuple[float, float] | None) -> None:
        """Clamp the TD target to ``bounds = (low, high)`` from now on (``None``: stop)."""
        self.sac.target_bounds = check_interval("q_target_bounds", bounds)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        sac_keys = {
            k: v for k, v in kwargs.items() if k in ("action", "reward", "done", "terminated")
        }
        if sac_keys:
            self.sac.set_keys(**sac_keys)
        self.sac.loss_mask_key = self.tensor_keys.valid

    @property
    def in_keys(self) -> list:
        keys = self.tensor_keys
        out = [keys.observation, keys.action, keys.valid]
        out += [(K.NEXT, keys.observation), (K.NEXT, keys.reward)]
        out += [(K.NEXT, keys.done), (K.NEXT, keys.terminated)]
        if self.recurrent:
            out += [keys.prev_action, self.policy_context.hidden_key, self.value_context.hidden_key]
        return out

    @property
    def out_keys(self) -> list[str]:
        return ["loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy", "valid_fraction"]

    @property
    def recurrent(self) -> bool:
        return self.policy_context is not None

    @property
    def actor_network(self) -> nn.Module:
        return self.sac.actor_network

    @property
    def policy(self) -> nn.Module:
        """The deployable policy: ``phi_p`` then the actor (MAPLE), or the actor (MOPO)."""
        if not self.recurrent:
            return self.sac.actor_network
        return TensorDictSequential(self.policy_context, self.sac.actor_network)

    @property
    def recurrent_states(self) -> dict[str, tuple[int, ...]]:
        """``{hidden_key: shape}`` of both extractors (empty for MOPO)."""
        if not self.recurrent:
            return {}
        return {e.hidden_key: e.hidden_shape for e in (self.policy_context, self.value_context)}

    @property
    def policy_recurrent_states(self) -> dict[str, tuple[int, ...]]:
        """``{hidden_key: shape}`` of the policy's own extractor (empty for MOPO)."""
        if not self.recurrent:
            return {}
        return {self.policy_context.hidden_key: self.policy_context.hidden_shape}

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """``actor`` (policy MLP + ``phi_p``), ``critic`` (Q1, Q2 + ``phi_v``), ``alpha``."""
        actor = list(self.sac.actor_network_params.values(True, True))
        critic = list(self.sac.qvalue_network_params.values(True, True))
        if self.recurrent:
            actor += list(self.policy_context.parameters())
            critic += list(self.value_context.parameters())
        return {"actor": actor, "critic": critic, "alpha": [self.sac.log_alpha]}

    def make_target_updater(self, tau: float = 5e-3) -> SoftUpdate:
        """Polyak averaging of the target critics, ``tau`` per step (paper: 5e-3)."""
        return SoftUpdate(self.sac, tau=tau)

    def _sac_keys(self) -> list:
        keys = self.tensor_keys
        return [
            keys.observation,
            keys.action,
            keys.valid,
            (K.NEXT, keys.observation),
            (K.NEXT, keys.reward),
            (K.NEXT, keys.terminated),
            (K.NEXT, keys.done),
        ]

    def sac_inputs(self, steps: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        """The tensordicts the actor loss and the critic loss read (contexts written in)."""
        td = steps.select(*self._sac_keys())
        if not self.recurrent:
            return td, td
        z_p, z_p_next = sequence_contexts(self.policy_context, steps, self.tensor_keys)
        z_v, z_v_next = sequence_contexts(self.value_context, steps, self.tensor_keys)
        td.set((K.NEXT, K.CONTEXT), z_p_next.detach())
        td.set((K.NEXT, VALUE_CONTEXT), z_v_next.detach())
        actor_td = td.clone(False)
        actor_td.set(K.CONTEXT, z_p)
        actor_td.set(VALUE_CONTEXT, z_v.detach())
        critic_td = td.clone(False)
        critic_td.set(K.CONTEXT, z_p.detach())
        critic_td.set(VALUE_CONTEXT, z_v)
        return actor_td, critic_td

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Losses on segments ``[B, T]`` (see :func:`~torchrl_maple.data.segment_steps`)."""
        steps = tensordict
        if steps.ndim != 2:
            raise ValueError(f"SequenceSACLoss needs segments [B, T], got {tuple(steps.shape)}")
        missing = [k for k in self.in_keys if k not in steps.keys(True)]
        if missing:
            raise KeyError(f"segments lack {missing}; build them with make_segments or the trainer")
        if resolve_precision(self.precision, steps.device) != "fp32":
            steps = zero_padding(steps, self.tensor_keys)
        with autocast(self.precision, steps.device):
            actor_td, critic_td = self.sac_inputs(steps)
            loss_actor, meta = self.sac.actor_loss(actor_td)
            loss_q, _ = self.sac.qvalue_v2_loss(critic_td)
        valid = steps[self.tensor_keys.valid].reshape(steps.shape)
        n_valid = valid.sum().clamp_min(1)
        log_prob = meta["log_prob"].reshape(steps.shape)
        per_step = self.sac.alpha_loss(log_prob)
        alpha_loss = torch.where(valid, per_step, 0.0).sum() / n_valid
        with torch.no_grad():
            entropy = -torch.where(valid, log_prob, 0.0).sum() / n_valid
        return TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_qvalue": loss_q,
                "loss_alpha": alpha_loss,
                "alpha": self.sac.log_alpha.detach().exp(),
                "entropy": entropy,
                "valid_fraction": valid.float().mean(),
            },
            batch_size=[],
        )

    @torch.no_grad()
    def q_value(self, steps: TensorDictBase) -> torch.Tensor:
        """Mean ``min(Q1, Q2)`` over the valid steps, for logging (no gradient)."""
        _, critic_td = self.sac_inputs(steps)
        critic, params = self.sac.qvalue_network, self.sac.qvalue_network_params
        qs = []
        for j in range(params.shape[0]):
            with params[j].to_module(critic):
                qs.append(critic(critic_td.clone(False))["state_action_value"])
        q = torch.stack(qs).min(0)[0].squeeze(-1)
        valid = steps[self.tensor_keys.valid].reshape(steps.shape)
        return torch.where(valid, q, 0.0).sum() / valid.sum().clamp_min(1)


def _check_loss_args(policy_context, value_context, gamma: float) -> None:
    if (policy_context is None) != (value_context is None):
        raise ValueError("pass both policy_context and value_context (MAPLE) or neither (MOPO)")
    if value_context is not None and value_context.context_key != VALUE_CONTEXT:
        raise ValueError(
            f"value_context must write {VALUE_CONTEXT!r}, got {value_context.context_key!r}"
        )
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}")
