"""One registry of the algorithms: name -> config, builder, policy loader, kind, display name.

Every part that names algorithms reads it: the recipes (``recipes/maple.py`` trains the
model-based ones, ``recipes/offline.py`` the model-free ones), the budgets
(:mod:`torchrl_maple.cli.budgets`), :func:`~torchrl_maple.load_policy` (which checkpoint reader
rebuilds the policy), the report's column order (:mod:`torchrl_maple.report`) and the Table 5
labels (:mod:`torchrl_maple.deploy.table5`). It imports nothing of the package: builders are
``"module:function"`` references resolved when a run builds one.

An :class:`Algorithm` is

* ``name``: the ``algo=`` choice, ``recipes/config/algo/<name>.yaml`` (:attr:`Algorithm.config`);
* ``label``: its display name (Table 5, figures);
* ``kind``: ``"model-based"`` (MAPLE's trainer: a world model, then SAC in it; the policy
  checkpoint is the MAPLE trainer's) or ``"model-free"`` (the offline trainer on the data);
* ``builder`` (model-free): ``(obs_dim, action_dim, low, high, norm, hparams) -> Baseline``, the
  loss with its networks, and ``defaults``: its default hyper-parameters;
* ``actor`` (model-free): the deployed actor's kind (``deterministic``, ``gaussian``,
  ``tanh_mean_gaussian``), whose checkpoint :func:`~torchrl_maple.load_policy` reads with the
  baselines' reader (:mod:`torchrl_maple.deploy.baselines`);
* ``module``: the module that registers it, imported on lookup (``None``: built in).

Adding a model-free algorithm is one module that calls :func:`register` (its builder and
defaults) plus one ``recipes/config/algo/<name>.yaml`` with ``name``, ``kind: offline``,
``module: <that module>`` and its ``hparams`` (docs/composing.md, "Adding an algorithm").

Examples:
    >>> get_algorithm("td3bc").label, get_algorithm("td3bc").kind
    ('TD3+BC', 'model-free')
    >>> algorithm_names("model-based")
    ('maple', 'maple200', 'mopo', 'mopo_loose')
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from torchrl_maple.errors import UnknownNameError

__all__ = [
    "MODEL_BASED",
    "MODEL_FREE",
    "Algorithm",
    "algorithm_names",
    "algorithms",
    "display_name",
    "get_algorithm",
    "on_register",
    "register",
    "sort_key",
]

MODEL_BASED = "model-based"
MODEL_FREE = "model-free"
KINDS = (MODEL_BASED, MODEL_FREE)


def _resolve(ref):
    """``"module:attr"`` (``attr`` may be ``NAME[key]``) as the object, else ``ref`` itself."""
    if not isinstance(ref, str):
        return ref
    module, _, attr = ref.partition(":")
    name, _, key = attr.partition("[")
    obj = getattr(importlib.import_module(module), name)
    return obj[key.rstrip("]")] if key else obj


@dataclass(frozen=True)
class Algorithm:
    """One algorithm of the registry (see the module's docstring for each field)."""

    name: str
    label: str
    kind: str
    builder: str | Callable | None = None
    defaults: str | Mapping | None = None
    actor: str | None = None
    module: str | None = None

    @property
    def recipe(self) -> str:
        """The recipe that trains it: ``maple`` (model-based) or ``offline`` (model-free)."""
        return "maple" if self.kind == MODEL_BASED else "offline"

    @property
    def config(self) -> str:
        """Its algo config, relative to the repository."""
        return f"recipes/config/algo/{self.name}.yaml"

    def build_function(self) -> Callable:
        """The builder (a model-free algorithm's), imported."""
        if self.builder is None:
            raise UnknownNameError("algo", self.name, f"is {self.kind}: it has no baseline builder")
        return _resolve(self.builder)

    def default_hparams(self) -> dict:
        """Its default hyper-parameters (a model-free algorithm's; ``{}`` otherwise)."""
        return dict(_resolve(self.defaults) or {})


_REGISTRY: dict[str, Algorithm] = {}
_HOOKS: list[Callable[[Algorithm], None]] = []


def register(algorithm: Algorithm) -> Algorithm:
    """Add ``algorithm`` (or replace its name's entry); the :func:`on_register` hooks see it."""
    if algorithm.kind not in KINDS:
        raise UnknownNameError("kind", algorithm.kind, f"not one of {list(KINDS)}")
    if algorithm.kind == MODEL_FREE and (algorithm.builder is None or algorithm.actor is None):
        raise UnknownNameError(
            "builder", algorithm.name, "a model-free algorithm needs a builder and an actor kind"
        )
    _REGISTRY[algorithm.name] = algorithm
    for hook in _HOOKS:
        hook(algorithm)
    return algorithm


def on_register(hook: Callable[[Algorithm], None]) -> None:
    """Call ``hook`` for every registered algorithm, now and later (the policy readers)."""
    _HOOKS.append(hook)
    for algorithm in list(_REGISTRY.values()):
        hook(algorithm)


def get_algorithm(name: str, *, module: str | None = None) -> Algorithm:
    """The entry of ``name``; ``module`` (an algo config's ``module``) is imported first, so
    that an algorithm outside the package registers itself.

    Raises:
        UnknownNameError: no entry of that name.
    """
    if module and name not in _REGISTRY:
        importlib.import_module(module)
    try:
        return _REGISTRY[str(name)]
    except KeyError:
        raise UnknownNameError(
            "algo", name, f"unknown algorithm; known: {', '.join(_REGISTRY)}"
        ) from None


def algorithms(kind: str | None = None) -> tuple[Algorithm, ...]:
    """The registered algorithms (of ``kind``), in registration order."""
    return tuple(a for a in _REGISTRY.values() if kind is None or a.kind == kind)


def algorithm_names(kind: str | None = None) -> tuple[str, ...]:
    """The registered names (of ``kind``), in registration order."""
    return tuple(a.name for a in algorithms(kind))


def display_name(name: str) -> str:
    """The label of ``name``, or ``name`` itself when no entry has it."""
    entry = _REGISTRY.get(str(name))
    return entry.label if entry is not None else str(name)


def sort_key(name: str) -> tuple[int, str]:
    """Registration order first, unknown names after them by name (tables' column order)."""
    order = list(_REGISTRY)
    return (order.index(name) if name in order else len(order), str(name))


_LOSSES = "torchrl_maple.baselines.losses"


def _model_free(name: str, label: str, actor: str) -> Algorithm:
    """A built-in baseline: ``baselines/losses.py``'s ``_<name>`` builder, CORL's defaults."""
    return Algorithm(
        name, label, MODEL_FREE, f"{_LOSSES}:_{name}", f"{_LOSSES}:CORL_DEFAULTS[{name}]", actor
    )


for _entry in (
    Algorithm("maple", "MAPLE-20", MODEL_BASED),
    Algorithm("maple200", "MAPLE-200", MODEL_BASED),
    Algorithm("mopo", "MOPO", MODEL_BASED),
    Algorithm("mopo_loose", "MOPO-loose", MODEL_BASED),
    _model_free("iql", "IQL", "tanh_mean_gaussian"),
    _model_free("cql", "CQL", "gaussian"),
    _model_free("td3bc", "TD3+BC", "deterministic"),
    _model_free("bc", "BC", "deterministic"),
):
    register(_entry)
