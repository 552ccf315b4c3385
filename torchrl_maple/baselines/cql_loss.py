"""CQL(H)'s conservative term as Kumar et al. (2020) and their reference code estimate it.

CQL(H) (Kumar et al. 2020, Eq. 4) pushes down ``log sum_a exp Q(s, a)`` at each data state and
pushes up ``Q(s, a_data)``. For continuous actions the paper's Appendix F estimates the
log-sum-exp by importance sampling, per state ``s``, over ``3 N`` actions: ``N`` uniform ones
(density ``prod 1 / (high - low)``), ``N`` from the policy at ``s`` and ``N`` from the policy
at the next state ``s'``, each Q-value taken **at s** and lowered by its proposal's log-density.
The authors' code (``rlkit/torch/sac/cql.py``), CORL's ``cql.py`` and d3rlpy compute exactly
this: one log-sum-exp over the ``3 N`` values of each state.

TorchRL 0.14's ``CQLLoss.cql_loss`` differs in three ways (the first pinned by
``tests/test_cql_loss.py``): it takes the log-sum-exp over the 3 proposals of each sample
index separately (a ``[B N, 3]`` tensor, then the mean over the ``N`` indices), it evaluates the
next-state policy's actions at ``s'`` instead of ``s``, and it draws the uniform proposal from
``[-1, 1]`` whatever the action bounds. :class:`CQLHLoss` keeps
every other part of ``CQLLoss`` (the SAC terms, alpha, the Lagrange variant) and replaces only
the conservative term with the reference's estimator.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.objectives import CQLLoss

from torchrl_maple.errors import ConfigError


class CQLHLoss(CQLLoss):
    """TorchRL's ``CQLLoss`` with the reference's CQL(H) estimator (module docstring).

    ``action_low`` and ``action_high`` bound the uniform proposal (TorchRL draws it from
    ``[-1, 1]`` whatever the action space; Pendulum's is ``[-2, 2]``).
    """

    def __init__(self, *args, action_low: float = -1.0, action_high: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        if not (math.isfinite(action_low) and math.isfinite(action_high)) or (
            action_high <= action_low
        ):
            raise ConfigError(
                "action_bounds",
                (action_low, action_high),
                "the uniform proposal needs finite bounds with low < high",
                "pass the env's action bounds, e.g. (-1.0, 1.0)",
            )
        self.action_low, self.action_high = float(action_low), float(action_high)

    def cql_proposals(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``3 N`` proposal actions of each data state, ``[B, 3 N, A]``, and their
        detached log-densities ``[B, 3 N]``: uniform, the policy at ``s``, the policy at
        ``s'``."""
        if tensordict.ndim != 1:
            raise ConfigError(
                "batch",
                tuple(tensordict.batch_size),
                "CQLHLoss takes a flat batch of transitions",
                "reshape the batch to one dimension, e.g. td.reshape(-1)",
            )
        n, batch = self.num_random, tensordict.shape[0]
        action = tensordict.get(self.tensor_keys.action)
        dim = action.shape[-1]
        uniform = torch.empty(batch, n, dim, dtype=action.dtype, device=action.device)
        uniform.uniform_(self.action_low, self.action_high)
        log_uniform = uniform.new_full(
            (batch, n), -dim * math.log(self.action_high - self.action_low)
        )
        params = self.actor_network_params
        here, log_here = self._get_policy_actions(tensordict.copy(), params, num_actions=n)
        there, log_there = self._get_policy_actions(
            tensordict.get("next").copy(), params, num_actions=n
        )
        actions = torch.cat(
            [
                uniform,
                here.get(self.tensor_keys.action).reshape(batch, n, dim),
                there.get(self.tensor_keys.action).reshape(batch, n, dim),
            ],
            1,
        )
        log_density = torch.cat(
            [log_uniform, log_here.reshape(batch, n), log_there.reshape(batch, n)], 1
        )
        return actions, log_density.detach()

    def cql_term(
        self, tensordict: TensorDictBase, actions: torch.Tensor, log_density: torch.Tensor
    ) -> torch.Tensor:
        """``[2, B]``: each critic's ``temp * logsumexp_j((Q(s, a_j) - log p_j) / temp) -
        Q(s, a_data)``, every proposal ``a_j`` taken at the data state ``s``."""
        batch = actions.shape[0]
        td = tensordict.select(*self.qvalue_network.in_keys, strict=False).exclude(
            self.tensor_keys.action
        )
        groups = []
        for part in actions.split(self.num_random, dim=1):  # one proposal kind at a time:
            n = part.shape[1]  # [B N, 256] activations stay in cache, [B 3N, 256] do not
            rows = td.apply(lambda x, n=n: x.repeat_interleave(n, dim=0), batch_size=[batch * n])
            rows.set(self.tensor_keys.action, part.reshape(batch * n, -1))
            q = self._vmap_qvalue_networkN0(rows, self.qvalue_network_params)
            groups.append(q.get(self.tensor_keys.state_action_value).reshape(-1, batch, n))
        q = torch.cat(groups, -1)
        temp = self.temperature
        ood = torch.logsumexp((q - log_density) / temp, dim=-1) * temp
        pred = torch.stack(
            [tensordict.get(self.tensor_keys.pred_q1), tensordict.get(self.tensor_keys.pred_q2)]
        ).reshape(-1, batch)
        return ood - pred

    def cql_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        if tensordict.get(self.tensor_keys.pred_q1, None) is None:
            raise KeyError(
                f"no {self.tensor_keys.pred_q1!r} in the batch: q_loss must run before cql_loss"
            )
        diff = self.cql_term(tensordict, *self.cql_proposals(tensordict)) * self.min_q_weight
        tensordict.set(self.tensor_keys.cql_q1_loss, diff[0])
        tensordict.set(self.tensor_keys.cql_q2_loss, diff[1])
        return self._reduce_loss(diff.sum(0), tensordict=tensordict), {}
