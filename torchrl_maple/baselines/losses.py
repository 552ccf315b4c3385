"""The four model-free baselines as compositions of TorchRL's losses.

* IQL (Kostrikov et al. 2022): :class:`torchrl.objectives.IQLLoss` -- expectile ``V`` (tau 0.7),
  advantage-weighted actor (beta 3), twin ``Q`` with a lagging target; cosine actor-lr schedule;
  a Gaussian actor around a tanh mean with a state-independent log-std (or CORL's deterministic
  variant); rewards scaled by ``1000 / (max - min return)``.
* CQL (Kumar et al. 2020): :class:`torchrl.objectives.CQLLoss` -- SAC with the conservative
  ``logsumexp Q - Q(data)`` term (weight 10, 10 sampled actions, no Lagrange), auto-tuned alpha;
  CORL's tanh-Gaussian actor and orthogonally initialised ``Q``; the conservative term is the
  reference's CQL(H) estimator (:class:`~torchrl_maple.baselines.cql_loss.CQLHLoss`).
* TD3+BC (Fujimoto & Gu 2021): :class:`torchrl.objectives.TD3BCLoss` -- TD3 with ``alpha = 2.5``
  and a BC term in the actor loss; actor and targets updated every second step.
* BC: :class:`torchrl.objectives.BCLoss` -- MSE of a deterministic tanh policy to the data.

A :class:`Baseline` groups a loss with its optimizer groups (each group is stepped on its own
terms; TorchRL's losses detach across groups, so a term moves only its group's parameters), its
target updater and the policy that is deployed. Hyper-parameters: ``docs/baselines.md``; the
per-task values of the references: ``recipes/config/baseline/<algo>/<task>.yaml``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import torch
from tensordict import TensorDict
from torchrl.objectives import BCLoss, CQLLoss, IQLLoss, SoftUpdate, TD3BCLoss

from torchrl_maple.algorithms import MODEL_FREE, algorithm_names, get_algorithm
from torchrl_maple.baselines.cql_loss import CQLHLoss
from torchrl_maple.baselines.hparams import CHOICES, check_hparams
from torchrl_maple.baselines.networks import (
    action_spec,
    make_cql_actor,
    make_deterministic_actor,
    make_iql_actor,
    make_qvalue,
    make_value,
)
from torchrl_maple.errors import ArgumentTypeError, ConfigError, UnknownNameError
from torchrl_maple.ranges import check_interval, one_of, positive_int


class _RegisteredDefaults(Mapping):
    """``DEFAULTS[name]``: the default hyper-parameters of each model-free algorithm of the
    registry (:mod:`torchrl_maple.algorithms`), built-in (CORL's, below) or registered."""

    def __getitem__(self, name: str) -> dict:
        if name not in algorithm_names(MODEL_FREE):
            raise KeyError(name)
        return get_algorithm(name).default_hparams()

    def __iter__(self):
        return iter(algorithm_names(MODEL_FREE))

    def __len__(self) -> int:
        return len(algorithm_names(MODEL_FREE))


BASELINES = algorithm_names(MODEL_FREE)
"""The built-in model-free algorithms (the registry's, :mod:`torchrl_maple.algorithms`)."""
DEFAULTS: Mapping[str, dict] = _RegisteredDefaults()

CORL_DEFAULTS: dict[str, dict] = {
    # CORL configs/offline/iql/*/medium_v2.yaml and algorithms/offline/iql.py
    "iql": dict(
        gamma=0.99,
        tau=0.005,
        expectile=0.7,
        temperature=3.0,
        actor_lr=3e-4,
        qvalue_lr=3e-4,
        value_lr=3e-4,
        hidden=[256, 256],
        actor_cosine_schedule=True,
        deterministic_actor=False,  # iql_deterministic (CORL: true on hopper-medium(-replay))
        normalize_reward=True,  # the paper's 1000 / (max - min return) on locomotion
    ),
    # CORL configs/offline/cql/*/medium_v2.yaml and algorithms/offline/cql.py
    "cql": dict(
        gamma=0.99,
        tau=0.005,
        actor_lr=3e-5,
        qvalue_lr=3e-4,
        alpha_lr=3e-5,
        min_q_weight=10.0,
        num_random=10,
        temperature=1.0,
        with_lagrange=False,
        max_q_backup=False,
        deterministic_backup=True,
        actor_hidden=[256, 256, 256],
        hidden=[256, 256, 256],
        orthogonal_init=True,
        normalize_reward=False,
        conservative_estimator="cql_h",  # "torchrl": CQLLoss's own (cql_loss.py's docstring)
    ),
    # CORL algorithms/offline/td3_bc.py (= Fujimoto & Gu's TD3_BC)
    "td3bc": dict(
        gamma=0.99,
        tau=0.005,
        alpha=2.5,
        policy_noise=0.2,
        noise_clip=0.5,
        policy_freq=2,
        actor_lr=3e-4,
        qvalue_lr=3e-4,
        hidden=[256, 256],
        normalize_reward=False,
    ),
    # CORL algorithms/offline/any_percent_bc.py with frac = 1 (all the data)
    "bc": dict(actor_lr=3e-4, hidden=[256, 256]),
}


class TD3BCQ1Loss(TD3BCLoss):
    """TorchRL's ``TD3BCLoss`` whose actor term evaluates the first critic only.

    Fujimoto & Gu's actor loss is ``-lambda Q1(s, pi(s)) + (pi(s) - a)^2`` with
    ``lambda = alpha / mean|Q1|``; TorchRL's ``actor_loss`` evaluates both critics (vmapped) and
    keeps the first, so half of that pass, forward and backward, is discarded work. Same value,
    same gradients (tested), same keys and metadata.
    """

    def actor_loss(self, tensordict):
        weights = self._maybe_get_priority_weight(tensordict)
        td = tensordict.select(*self.actor_network.in_keys, strict=False)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            td = self.actor_network(td)
        q_td = td.select(*self.qvalue_network.in_keys, strict=False)
        q1_params = self._cached_detach_qvalue_network_params[0]
        with q1_params.to_module(self.qvalue_network, preserve_module_state=False):
            q1 = self.qvalue_network(q_td).get(self.tensor_keys.state_action_value).squeeze(-1)
        action = self.tensor_keys.action
        bc_loss = torch.nn.functional.mse_loss(td.get(action), tensordict.get(action))
        lmbd = self.alpha / q1.abs().mean().detach()
        loss = self._reduce_loss(-lmbd * q1 + bc_loss, tensordict=tensordict, weights=weights)
        metadata = {"state_action_value_actor": q1.detach(), "bc_loss": bc_loss.detach()}
        return loss, {**metadata, "lmbd": lmbd}


class IQLSharedLoss(IQLLoss):
    """TorchRL's ``IQLLoss`` with the reference's single pass over ``(s, a)``.

    CORL's ``iql.py`` evaluates the target ``min Q(s, a)`` and ``V(s)`` once per update and uses
    the advantage for both the expectile value loss and the actor's weights; TorchRL's
    ``actor_loss`` and ``value_loss`` each evaluate both (the actor's under ``no_grad``). Same
    terms, same gradients (tested), same output keys (``loss_actor``, ``loss_qvalue``,
    ``loss_value``, ``entropy``).
    """

    def forward(self, tensordict):
        keys = self.tensor_keys
        td_q = tensordict.select(*self.qvalue_network.in_keys, strict=False)
        td_q = self._vmap_qvalue_networkN0(td_q, self.target_qvalue_network_params)
        min_q = td_q.get(keys.state_action_value).min(0)[0].squeeze(-1).detach()
        td_v = tensordict.select(*self.value_network.in_keys, strict=False)
        with self.value_network_params.to_module(self.value_network, preserve_module_state=False):
            self.value_network(td_v)
        value = td_v.get(keys.value).squeeze(-1)
        loss_value = self.loss_value_diff(min_q - value, self.expectile)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            dist = self.actor_network.get_dist(tensordict)
        log_prob = dist.log_prob(tensordict.get(keys.action))
        exp_a = torch.exp((min_q - value.detach()) * self.temperature).clamp_max(100)
        loss_qvalue, metadata = self.qvalue_loss(tensordict)
        tensordict.set(keys.priority, metadata["td_error"].max(0).values)
        out = {
            "loss_actor": self._reduce_loss(-(exp_a * log_prob), tensordict=tensordict),
            "loss_qvalue": loss_qvalue,
            "loss_value": self._reduce_loss(loss_value, tensordict=tensordict),
            "entropy": -log_prob.detach().mean(),
        }
        return TensorDict(out)


@dataclass
class OptimGroup:
    """Parameters stepped by one Adam on the sum of ``terms``, every ``every`` updates."""

    params: list[torch.nn.Parameter]
    lr: float
    terms: tuple[str, ...]
    every: int = 1


@dataclass
class Baseline:
    """A TorchRL loss, its optimizer groups, target updater and the policy to deploy."""

    name: str
    loss: torch.nn.Module
    policy: torch.nn.Module
    groups: dict[str, OptimGroup]
    target_updater: SoftUpdate | None = None
    target_every: int = 1
    cosine_groups: tuple[str, ...] = ()
    hparams: dict = field(default_factory=dict)
    group_methods: dict[str, str] = field(default_factory=dict)
    """Per group, the loss's method computing only that group's terms (TD3+BC: ``actor_loss``,
    ``qvalue_loss``), so that a group not due at a step is not computed at all."""
    step_order: tuple[str, ...] = ()
    """Groups stepped in turn within an update, each on its own loss, backward and optimiser
    step, so that a later group reads the parameters an earlier one has just stepped (TD3+BC:
    ``("qvalue", "actor")``, the actor's loss against the updated critic, as in Fujimoto & Gu's
    ``TD3_BC.train``, CORL, d3rlpy and TorchRL's sota ``td3_bc``). Empty: one summed loss, one
    step (the references of IQL and CQL evaluate all their terms before any step)."""
    obs_dim: int | None = None
    """The observation size the networks read (set by :func:`make_baseline`)."""
    action_dim: int | None = None
    """The action size the networks read and write (set by :func:`make_baseline`)."""


def _params(td_params) -> list[torch.nn.Parameter]:
    """The trainable leaves of a loss's parameter TensorDict (not the normaliser's buffers)."""
    return [p for p in td_params.flatten_keys().values() if p.requires_grad]


def _hparams(name: str, overrides: dict | None) -> dict:
    """The defaults of baseline ``name`` updated by ``overrides``, each checked
    (:func:`~torchrl_maple.baselines.hparams.check_hparams`: a name the baseline lacks, a
    value of the wrong type or range is a ``ConfigError``)."""
    names = algorithm_names(MODEL_FREE)
    if name not in names:
        raise UnknownNameError(
            "name", name, f"unknown baseline; choose one of {list(names)}", f"pass {names[0]!r}"
        )
    hp = get_algorithm(name).default_hparams()
    if overrides is not None and not isinstance(overrides, Mapping):
        raise ArgumentTypeError(
            "hparams", overrides, "must be a mapping of names to values", "e.g. {'tau': 0.005}"
        )
    check_hparams(name, overrides or {}, prefix="hparams")
    hp.update(overrides or {})
    return hp


def _check_sizes(obs_dim, action_dim, action_bounds) -> tuple[float, float]:
    """Positive dimensions and finite action bounds ``low < high``; returns the bounds."""
    positive_int("obs_dim", obs_dim, maximum=1_000_000)
    positive_int("action_dim", action_dim, maximum=1_000_000)
    low, high = check_interval("action_bounds", action_bounds) or (math.nan, math.nan)
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ConfigError(
            "action_bounds",
            action_bounds,
            "must be finite (the actor squashes into them)",
            "pass the env's action bounds, e.g. (-1.0, 1.0)",
        )
    return low, high


def make_baseline(
    name: str,
    obs_dim: int,
    action_dim: int,
    *,
    action_bounds: tuple[float, float] = (-1.0, 1.0),
    obs_mean: torch.Tensor | None = None,
    obs_std: torch.Tensor | None = None,
    hparams: dict | None = None,
    seed: int | None = None,
    vmap: bool = False,
    lean: bool = True,
) -> Baseline:
    """Build baseline ``name`` (``iql``, ``cql``, ``td3bc``, ``bc``) with CORL's defaults.

    ``seed`` seeds torch's global generator before the networks are initialised, so that one
    seed gives one set of initial weights (``None``: the generator as it stands). ``vmap``:
    the losses evaluate their twin ``Q`` with ``torch.vmap`` (TorchRL's default), whose batched
    matmuls cost ~2x the plain ones on CPU at these sizes; ``False`` (the default) passes
    ``deactivate_vmap=True``: the same values, each ``Q`` in turn (``bench/baselines.py``).
    ``lean=False``: TorchRL's ``IQLLoss`` and ``TD3BCLoss`` as they are (otherwise
    :class:`IQLSharedLoss` and :class:`TD3BCQ1Loss`: the same terms, less repeated work).

    Examples:
        >>> b = make_baseline("td3bc", 3, 1, action_bounds=(-2.0, 2.0))
        >>> sorted(b.groups), b.groups["actor"].every
        (['actor', 'qvalue'], 2)
    """
    hp = _hparams(name, hparams)
    low, high = _check_sizes(obs_dim, action_dim, action_bounds)
    norm = dict(obs_mean=obs_mean, obs_std=obs_std)
    builder = get_algorithm(name).build_function()  # the registry's entry
    if seed is not None:
        torch.manual_seed(int(seed))
    with warnings.catch_warnings():  # TorchRL's notice about its own target-parameter names
        warnings.filterwarnings("ignore", message=".*wasn't part of the annotations.*")
        impl = {"_vmap": vmap, "_lean": lean}
        baseline = builder(obs_dim, action_dim, low, high, norm, {**hp, **impl})
    baseline.hparams = hp
    baseline.obs_dim, baseline.action_dim = int(obs_dim), int(action_dim)
    return baseline


def _iql(obs_dim, action_dim, low, high, norm, hp) -> Baseline:
    actor = make_iql_actor(
        obs_dim,
        action_dim,
        hidden=hp["hidden"],
        action_low=low,
        action_high=high,
        deterministic=bool(hp["deterministic_actor"]),
        **norm,
    )
    q = make_qvalue(obs_dim, action_dim, hidden=hp["hidden"], **norm)
    v = make_value(obs_dim, hidden=hp["hidden"], **norm)
    loss = (IQLSharedLoss if hp["_lean"] else IQLLoss)(
        actor,
        q,
        v,
        loss_function="l2",
        temperature=hp["temperature"],
        expectile=hp["expectile"],
        deactivate_vmap=not hp["_vmap"],
    )
    loss.make_value_estimator(gamma=hp["gamma"])
    groups = {
        "actor": OptimGroup(_params(loss.actor_network_params), hp["actor_lr"], ("loss_actor",)),
        "qvalue": OptimGroup(
            _params(loss.qvalue_network_params), hp["qvalue_lr"], ("loss_qvalue",)
        ),
        "value": OptimGroup(_params(loss.value_network_params), hp["value_lr"], ("loss_value",)),
    }
    cosine = ("actor",) if hp["actor_cosine_schedule"] else ()
    return Baseline("iql", loss, actor, groups, SoftUpdate(loss, tau=hp["tau"]), 1, cosine)


def _cql(obs_dim, action_dim, low, high, norm, hp) -> Baseline:
    actor = make_cql_actor(
        obs_dim, action_dim, hidden=hp["actor_hidden"], action_low=low, action_high=high, **norm
    )
    orthogonal = bool(hp["orthogonal_init"])
    q = make_qvalue(obs_dim, action_dim, hidden=hp["hidden"], orthogonal_init=orthogonal, **norm)
    estimator = hp["conservative_estimator"]
    one_of("conservative_estimator", estimator, CHOICES["conservative_estimator"])
    extra = dict(action_low=low, action_high=high) if estimator == "cql_h" else {}
    loss = (CQLHLoss if estimator == "cql_h" else CQLLoss)(
        actor,
        q,
        loss_function="l2",
        action_spec=action_spec(action_dim, low, high),
        min_q_weight=hp["min_q_weight"],
        num_random=hp["num_random"],
        temperature=hp["temperature"],
        with_lagrange=hp["with_lagrange"],
        max_q_backup=hp["max_q_backup"],
        deterministic_backup=hp["deterministic_backup"],
        deactivate_vmap=not hp["_vmap"],
        **extra,
    )
    loss.make_value_estimator(gamma=hp["gamma"])
    groups = {
        "actor": OptimGroup(_params(loss.actor_network_params), hp["actor_lr"], ("loss_actor",)),
        "qvalue": OptimGroup(
            _params(loss.qvalue_network_params), hp["qvalue_lr"], ("loss_qvalue", "loss_cql")
        ),
        "alpha": OptimGroup([loss.log_alpha], hp["alpha_lr"], ("loss_alpha",)),
    }
    return Baseline("cql", loss, actor, groups, SoftUpdate(loss, tau=hp["tau"]))


def _td3bc(obs_dim, action_dim, low, high, norm, hp) -> Baseline:
    actor = make_deterministic_actor(
        obs_dim, action_dim, hidden=hp["hidden"], action_low=low, action_high=high, **norm
    )
    q = make_qvalue(obs_dim, action_dim, hidden=hp["hidden"], **norm)
    max_action = max(abs(low), abs(high))
    loss = (TD3BCQ1Loss if hp["_lean"] else TD3BCLoss)(
        actor,
        q,
        bounds=(low, high),
        policy_noise=hp["policy_noise"] * max_action,
        noise_clip=hp["noise_clip"] * max_action,
        alpha=hp["alpha"],
        loss_function="l2",
        deactivate_vmap=not hp["_vmap"],
    )
    loss.make_value_estimator(gamma=hp["gamma"])
    every = int(hp["policy_freq"])
    groups = {
        "actor": OptimGroup(
            _params(loss.actor_network_params), hp["actor_lr"], ("loss_actor",), every
        ),
        "qvalue": OptimGroup(
            _params(loss.qvalue_network_params), hp["qvalue_lr"], ("loss_qvalue",)
        ),
    }
    methods = {"actor": "actor_loss", "qvalue": "qvalue_loss"}
    updater = SoftUpdate(loss, tau=hp["tau"])
    return Baseline(
        "td3bc",
        loss,
        actor,
        groups,
        updater,
        every,
        group_methods=methods,
        step_order=("qvalue", "actor"),
    )


def _bc(obs_dim, action_dim, low, high, norm, hp) -> Baseline:
    actor = make_deterministic_actor(
        obs_dim, action_dim, hidden=hp["hidden"], action_low=low, action_high=high, **norm
    )
    loss = BCLoss(actor, loss_function="mse")
    groups = {"actor": OptimGroup(_params(loss.actor_network_params), hp["actor_lr"], ("loss_bc",))}
    return Baseline("bc", loss, actor, groups)
