"""Validate first: every check a run needs, done before any collection, training or writing.

A MAPLE run at the paper's scale trains a world model for hours before its first policy update;
a wrong setting found after that wastes all of it. The recipes call these functions first:


The range primitives these are built of are in :mod:`torchrl_maple.ranges`, the dataset checks
in :mod:`torchrl_maple.data.checks`, the world-model file check in
:mod:`torchrl_maple.world_model.file_format` and the resume checks in
:mod:`torchrl_maple.checkpoint`.

All raise :class:`~torchrl_maple.errors.ConfigError`, :class:`~torchrl_maple.errors.DatasetError`
or :class:`~torchrl_maple.errors.CheckpointError`. Sections are plain mappings (the library never
sees hydra).
"""

from __future__ import annotations
