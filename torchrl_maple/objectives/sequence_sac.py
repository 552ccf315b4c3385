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
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_maple import keys as K
from torchrl_maple.modules.actor_critic import VALUE_CONTEXT
from torchrl_maple.modules.context import ContextExtractor

_SAC_KEYS = (
    K.OBSERVATION,
    K.ACTION,
    K.VALID,
    K.NEXT_OBSERVATION,
    K.NEXT_REWARD,
    K.NEXT_TERMINATED,
    K.NEXT_DONE,
)


def sequence_contexts(extractor: ContextExtractor, steps: TensorDictBase) -> tuple:
    """Contexts ``z [B, T, C]`` and next-step contexts ``z' [B, T, C]`` of segments ``[B, T]``.

    ``steps`` holds ``observation``, ``prev_action``, ``action``, ``("next", "observation")``,
    ``valid`` and the start state at ``extractor.hidden_key`` (``[B, T, 1, hidden]`` or
    ``[B, 1, hidden]``; only its first step is read). Gradients flow into the extractor.
    """
    if steps.ndim != 2:
        raise ValueError(f"segments must have batch dims [B, T], got {tuple(steps.shape)}")
    b, t = steps.shape
    obs, prev = steps[K.OBSERVATION], steps[K.PREV_ACTION]
    next_obs, action = steps[K.NEXT_OBSERVATION], steps[K.ACTION]
    valid = steps[K.VALID].reshape(b, t)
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


class SequenceSACLoss(nn.Module):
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

    The ``forward`` returns a TensorDict of scalar losses (``loss_actor``, ``loss_qvalue``,
    ``loss_alpha``, summing them and one backward trains every part) and detached diagnostics.

    Examples:
        >>> from torchrl_maple.modules import ContextExtractor, make_actor, make_critic
        >>> loss = SequenceSACLoss(make_actor(3, 1), make_critic(3, 1),
        ...                        ContextExtractor(3, 1),
        ...                        ContextExtractor(3, 1, hidden_key="value_hidden",
        ...                                         context_key="value_context"), action_dim=1)
        >>> sorted(loss.parameter_groups())
        ['actor', 'alpha', 'critic']
    """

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
    ):
        super().__init__()
        if (policy_context is None) != (value_context is None):
            raise ValueError("pass both policy_context and value_context (MAPLE) or neither (MOPO)")
        if value_context is not None and value_context.context_key != VALUE_CONTEXT:
            raise ValueError(
                f"value_context must write {VALUE_CONTEXT!r}, got {value_context.context_key!r}"
            )
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.policy_context, self.value_context = policy_context, value_context
        self.sac = SACLoss(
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
        self.sac.loss_mask_key = K.VALID
        _ = self.sac.target_entropy  # materialise the lazy buffer: state_dicts match from the start
        self.sac.make_value_estimator(gamma=gamma)
        self.gamma = gamma

    @property
    def recurrent(self) -> bool:
        return self.policy_context is not None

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

    def sac_inputs(self, steps: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        """The tensordicts the actor loss and the critic loss read (contexts written in)."""
        td = steps.select(*_SAC_KEYS)
        if not self.recurrent:
            return td, td
        z_p, z_p_next = sequence_contexts(self.policy_context, steps)
        z_v, z_v_next = sequence_contexts(self.value_context, steps)
        td.set((K.NEXT, K.CONTEXT), z_p_next.detach())
        td.set((K.NEXT, VALUE_CONTEXT), z_v_next.detach())
        actor_td = td.clone(False)
        actor_td.set(K.CONTEXT, z_p)
        actor_td.set(VALUE_CONTEXT, z_v.detach())
        critic_td = td.clone(False)
        critic_td.set(K.CONTEXT, z_p.detach())
        critic_td.set(VALUE_CONTEXT, z_v)
        return actor_td, critic_td

    def forward(self, steps: TensorDictBase) -> TensorDict:
        """Losses on segments ``[B, T]`` (see :func:`~torchrl_maple.data.segment_steps`)."""
        if steps.ndim != 2:
            raise ValueError(f"SequenceSACLoss needs segments [B, T], got {tuple(steps.shape)}")
        missing = [k for k in _SAC_KEYS if k not in steps.keys(True)]
        if missing:
            raise KeyError(f"segments lack {missing}; build them with make_segments or the trainer")
        actor_td, critic_td = self.sac_inputs(steps)
        loss_actor, meta = self.sac.actor_loss(actor_td)
        loss_q, _ = self.sac.qvalue_v2_loss(critic_td)
        alpha_loss = self.sac._reduce_loss(self.sac.alpha_loss(meta["log_prob"]), actor_td)
        valid = steps[K.VALID].reshape(steps.shape)
        with torch.no_grad():
            n_valid = valid.sum().clamp_min(1)
            entropy = -(meta["log_prob"] * valid).sum() / n_valid
        return TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_qvalue": loss_q,
                "loss_alpha": alpha_loss,
                "alpha": self.sac._alpha.detach(),
                "entropy": entropy,
                "valid_fraction": valid.float().mean(),
            },
            batch_size=[],
        )

    def q_value(self, steps: TensorDictBase) -> torch.Tensor:
        """Mean ``min(Q1, Q2)`` over the valid steps, for logging (no gradient)."""
        with torch.no_grad():
            _, critic_td = self.sac_inputs(steps)
            td_q = self.sac._vmap_qnetworkN0(
                critic_td.select(*self.sac.qvalue_network.in_keys, strict=False),
                self.sac.qvalue_network_params,
            )
            q = td_q.get("state_action_value").min(0)[0].squeeze(-1)
            valid = steps[K.VALID].reshape(steps.shape)
            return (q * valid).sum() / valid.sum().clamp_min(1)
