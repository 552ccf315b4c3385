"""A baseline's hyper-parameters (``algo.hparams``), checked against its defaults.

Each value must have the type of its default (CORL's, :data:`~torchrl_maple.baselines.DEFAULTS`,
the algorithm registry's view): switches boolean, widths lists of ints >= 1, counts ints >= 1,
the :data:`UNIT` ones in ``(0, 1]``, learning rates > 0, the :data:`CHOICES` one of their
names, others >= 0; a name the baseline does not have is an
:class:`~torchrl_maple.errors.UnknownNameError` listing the ones it has. A new algorithm
registered with its defaults is checked the same way, with no change here.
"""

from __future__ import annotations

from collections.abc import Mapping

from torchrl_maple.ranges import layer_widths, number_in, one_of, positive_int

__all__ = ["CHOICES", "UNIT", "check_hparams"]

UNIT = ("gamma", "tau", "expectile")
"""Hyper-parameters in ``(0, 1]``."""

CHOICES = {"conservative_estimator": ("cql_h", "torchrl")}
"""Hyper-parameters that name one of a few choices."""


def check_hparams(algo: str, hparams: Mapping, prefix: str = "algo.hparams") -> None:
    """A baseline's hyper-parameters, each of the type of its default (CORL's): switches
    boolean, widths lists of ints >= 1, counts ints >= 1, learning rates > 0, others >= 0."""
    from torchrl_maple.baselines.losses import DEFAULTS
    from torchrl_maple.configs.run import check_bool  # here: importing configs imports hydra

    defaults = DEFAULTS.get(algo, {})  # the registry's view: built-in and registered algorithms
    for name, value in hparams.items():
        key, default = f"{prefix}.{name}", defaults.get(name)
        if name not in defaults:
            one_of(f"{prefix}", name, sorted(defaults))
        elif isinstance(default, str):
            one_of(key, value, CHOICES[name])
        elif isinstance(default, bool):
            check_bool(key, value)
        elif isinstance(default, list):
            layer_widths(key, value)
        elif isinstance(default, int):
            positive_int(key, value)
        elif name in UNIT:
            number_in(key, value, 0.0, 1.0, open_low=True)
        elif name.endswith("lr"):
            number_in(key, value, 0.0, open_low=True)
        else:
            number_in(key, value, 0.0)
