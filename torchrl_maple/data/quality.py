"""A dataset's quality and task name, the D4RL way (``hopper-medium-replay``).

D4RL names a dataset by its env family and the behaviour that collected it: ``random``,
``medium``, ``expert``, ``medium-replay`` (the paper's "mixed") and ``medium-expert``. The
quality comes from the metadata's ``quality``, else its ``behavior_policy``, else a D4RL-style
file name; the recipes' task choice and every ``summary.json``'s ``task`` read it here.
"""

from __future__ import annotations

import os

from torchrl_maple.data.scores import env_family

__all__ = ["QUALITIES", "dataset_quality", "quality_in", "task_name"]

# longest first: "medium-expert" must not be read as "medium"
QUALITIES = ("medium-expert", "medium-replay", "random", "medium", "expert")
ALIASES = {"mixed": "medium-replay", "med-expert": "medium-expert", "replay": "medium-replay"}


def quality_in(text: object) -> str | None:
    """The quality a text names (``"hopper_medium_replay"`` -> ``"medium-replay"``), if any."""
    text = str(text).lower().replace("_", "-")
    for quality in QUALITIES:
        if quality in text:
            return quality
    for alias, quality in ALIASES.items():
        if alias in text:
            return quality
    return None


def dataset_quality(dataset) -> str | None:
    """``random`` / ``medium`` / ... from the metadata, else from a D4RL-style file name.

    Examples:
        >>> from types import SimpleNamespace as NS
        >>> dataset_quality(NS(metadata={}, path="hopper-medium-replay-v2.hdf5"))
        'medium-replay'
        >>> dataset_quality(NS(metadata={"behavior_policy": "uniform"}, path="data.hdf5")) is None
        True
    """
    meta = dataset.metadata or {}
    if meta.get("quality"):
        return quality_in(meta["quality"])
    for text in (meta.get("behavior_policy"), os.path.basename(str(dataset.path or ""))):
        if text and (quality := quality_in(text)):
            return quality
    return None


def task_name(env_id: str | None, quality: str | None) -> str | None:
    """``("Hopper-v5", "medium-replay") -> "hopper-medium-replay"`` (``None`` if either is).

    Examples:
        >>> task_name("HalfCheetah-v5", "medium-expert")
        'halfcheetah-medium-expert'
    """
    if not env_id or not quality:
        return None
    return f"{env_family(str(env_id))}-{quality}"
