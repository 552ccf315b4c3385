"""The base of the package's typed configs: TorchRL's ``ConfigBase`` with the config's keys.

Each config is a dataclass (:class:`~torchrl.trainers.algorithms.configs.common.ConfigBase`,
TorchRL's configuration system) whose ``__post_init__`` checks its own values once, raising
:class:`~torchrl_maple.errors.ConfigError` with the key a user writes: the recipes' YAML key
(``trainer.batch_size``, ``algo.penalty_coef``, ``seed``). :meth:`SectionConfig.from_config`
builds a config from a run's plain config (each field read from its section); ``prefixes``
names the sections elsewhere (a budget's ``budget.algos.mopo.trainer``).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator, Mapping
from contextvars import ContextVar
from typing import Any, ClassVar

__all__ = ["SectionConfig"]


def _store_entries(node, prefix: tuple = ()) -> set[tuple]:
    """Every ``(group..., name)`` of hydra's ``ConfigStore`` repo."""
    out = set()
    for key, value in node.items():
        if isinstance(value, dict):
            out |= _store_entries(value, (*prefix, key))
        else:
            out.add((*prefix, key))
    return out


def _prune(node: dict) -> None:
    """Drop the groups left empty."""
    for key in [k for k, v in node.items() if isinstance(v, dict)]:
        _prune(node[key])
        if not node[key]:
            del node[key]


def _is_torchrls(entry) -> bool:
    """A ``ConfigStore`` entry of TorchRL's own configs (a dataclass of ``torchrl``)."""
    from omegaconf import OmegaConf

    node = getattr(entry, "node", None)
    kind = OmegaConf.get_type(node) if OmegaConf.is_config(node) else None
    return getattr(kind, "__module__", "").startswith("torchrl.")


def _import_config_base():
    """TorchRL's ``ConfigBase``, without TorchRL's configs left in hydra's ``ConfigStore``.

    Importing ``torchrl.trainers.algorithms.configs`` stores its configs under groups such as
    ``env``, ``logger`` and ``trainer``; the recipes' YAML has its own ``logger/csv.yaml`` and
    top-level keys such as ``env``, which hydra would then read as those groups (a schema
    merge of ``logger/csv``, ``env=...`` as a group override). Those entries are taken out
    again, whoever imported TorchRL's configs first: :func:`torchrl_maple.configs.register_configs`
    stores ours under a group of their own, and
    ``torchrl.trainers.algorithms.configs._register_configs()`` stores TorchRL's again.
    """
    from hydra.core.config_store import ConfigStore
    from torchrl.trainers.algorithms.configs.common import ConfigBase

    repo = ConfigStore.instance().repo
    for entry in sorted(_store_entries(repo), key=len, reverse=True):
        node = repo
        for part in entry[:-1]:
            node = node[part]
        if _is_torchrls(node.get(entry[-1])):
            node.pop(entry[-1])
    _prune(repo)
    return ConfigBase


ConfigBase = _import_config_base()

_PREFIXES: ContextVar[Mapping[str, str] | None] = ContextVar(
    "torchrl_maple_config_prefixes", default=None
)


@contextlib.contextmanager
def _named_sections(prefixes: Mapping[str, str] | None) -> Iterator[None]:
    token = _PREFIXES.set(dict(prefixes or {}))
    try:
        yield
    finally:
        _PREFIXES.reset(token)


@dataclasses.dataclass
class SectionConfig(ConfigBase):
    """A config whose fields live in sections of a run's config (``section``, or
    ``field_sections[name]``; ``""``: the top level). Subclasses check their values in
    :meth:`check`, which ``__post_init__`` calls once."""

    section: ClassVar[str] = ""
    """The run-config section most fields are read from (``trainer``, ``algo``, ...)."""
    field_sections: ClassVar[Mapping[str, str]] = {}
    """Fields read from another section than :attr:`section`."""

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Raise :class:`~torchrl_maple.errors.ConfigError` for a value out of its range."""

    @classmethod
    def section_of(cls, name: str) -> str:
        return cls.field_sections.get(name, cls.section)

    @classmethod
    def key(cls, name: str) -> str:
        """The user-facing key of field ``name`` (``trainer.batch_size``)."""
        section = cls.section_of(name)
        section = (_PREFIXES.get() or {}).get(section, section)
        return f"{section}.{name}" if section else name

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The fields a user sets (not ``_target_``)."""
        return tuple(f.name for f in dataclasses.fields(cls) if not f.name.startswith("_"))

    @classmethod
    def from_config(
        cls, cfg: Mapping[str, Any], prefixes: Mapping[str, str] | None = None, **overrides
    ):
        """The config of ``cfg`` (a plain run config: ``{"trainer": {...}, "algo": {...}}``),
        each field from its section, missing ones at their defaults; keys the config does not
        know are left alone. ``prefixes`` renames sections in error keys."""
        values = {}
        for name in cls.field_names():
            section = cls.section_of(name)
            part = cfg if not section else (cfg.get(section) or {})
            if name in part:
                values[name] = part[name]
        values.update(overrides)
        with _named_sections(prefixes):
            return cls(**values)

    def to_dict(self) -> dict:
        """The settings as a plain dict (no ``_target_``)."""
        return {name: getattr(self, name) for name in self.field_names()}
