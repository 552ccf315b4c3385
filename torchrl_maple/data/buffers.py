"""Replay buffers for offline transitions, offline segments and imagined (model) segments."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer


def make_transition_buffer(
    data: TensorDict, batch_size: int, device: str | torch.device = "cpu"
) -> TensorDictReplayBuffer:
    """A buffer holding all of ``data`` (flat ``[N]`` transitions), sampled uniformly."""
    buffer = make_fifo_buffer(data.shape[0], batch_size, device)
    buffer.extend(data)
    return buffer


def make_fifo_buffer(
    capacity: int, batch_size: int, device: str | torch.device = "cpu"
) -> TensorDictReplayBuffer:
    """A FIFO buffer of ``capacity`` items (segments or transitions), sampled uniformly.

    TorchRL's ``LazyTensorStorage`` with its default round-robin writer overwrites the oldest
    items first: MAPLE's model pool keeps the last rounds of imagined segments this way.
    """
    if capacity < 1 or batch_size < 1:
        raise ValueError(f"capacity and batch_size must be >= 1, got {capacity}, {batch_size}")
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity, device=device),
        sampler=RandomSampler(),
        batch_size=batch_size,
    )


def make_segment_buffer(
    segments: TensorDict | None,
    batch_size: int,
    capacity: int | None = None,
    device: str | torch.device = "cpu",
) -> TensorDictReplayBuffer:
    """A buffer of segments ``[S]`` (see :func:`make_segments`); FIFO when ``capacity`` is set.

    With ``segments`` and no ``capacity`` it holds exactly those segments (the offline pool).
    """
    if capacity is None:
        if segments is None:
            raise ValueError("make_segment_buffer needs segments or a capacity")
        capacity = segments.shape[0]
    buffer = make_fifo_buffer(capacity, batch_size, device)
    if segments is not None:
        buffer.extend(segments)
    return buffer
