"""D4RL normalized score, ``100 * (R - R_random) / (R_expert - R_random)``.

Reference returns are D4RL's (Fu et al., 2020), keyed by env family so that ``Hopper-v5``,
``hopper-medium-v2`` and this project's dataset names (``halfcheetah-medium-v5``) all resolve.
"""

from __future__ import annotations

import re

import torch

REFERENCE_SCORES: dict[str, tuple[float, float]] = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
}
"""family -> (random return, expert return), D4RL's ``REF_MIN_SCORE`` / ``REF_MAX_SCORE``."""

CANONICAL_GYM_IDS: dict[str, str] = {
    "hopper": "Hopper-v5",
    "halfcheetah": "HalfCheetah-v5",
    "walker2d": "Walker2d-v5",
    "ant": "Ant-v5",
    "pendulum": "Pendulum-v1",
}
"""family -> the gymnasium env that stands for it here."""


def env_family(name: str) -> str:
    """The family of an env or dataset name: ``"HalfCheetah-v5" -> "halfcheetah"``.

    The first ``-``/``/``-separated token, lower-cased, without ``_`` (``half_cheetah``).

    Examples:
        >>> env_family("hopper-medium-v2"), env_family("Walker2d-v5")
        ('hopper', 'walker2d')
    """
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"env name must be a non-empty string, got {name!r}")
    token = re.split(r"[-/:\s]", name.strip().split("/")[-1])[0]
    return token.lower().replace("_", "")


def reference_scores(env: str) -> tuple[float, float]:
    """(random, expert) reference returns of ``env``'s family; a clear error if it has none."""
    family = env_family(env)
    if family not in REFERENCE_SCORES:
        known = ", ".join(sorted(REFERENCE_SCORES))
        raise KeyError(
            f"no D4RL reference scores for env {env!r} (family {family!r}); known families: "
            f"{known}. Add yours to torchrl_maple.data.REFERENCE_SCORES or report raw returns."
        )
    return REFERENCE_SCORES[family]


def normalized_score(returns: float | torch.Tensor, env: str) -> float | torch.Tensor:
    """D4RL normalized score of ``returns`` (a number or a tensor) for ``env``."""
    low, high = reference_scores(env)
    return 100.0 * (returns - low) / (high - low)
