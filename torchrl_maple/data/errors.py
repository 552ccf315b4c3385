"""The one error type raised for bad offline data (defined in :mod:`torchrl_maple.errors`)."""

from __future__ import annotations

from torchrl_maple.errors import DatasetError

__all__ = ["DatasetError"]
