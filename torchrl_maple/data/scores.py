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
    "pendulum": (-1207.56, -184.55),
    "inverteddoublependulum": (49.09, 9355.03),
    "reacher": (-43.29, -5.38),
    "pusher": (-149.22, -38.52),
    "mountaincarcontinuous": (-33.25, -0.71),
    "swimmer": (0.8, 52.04),
}
"""family -> (random return, expert return), D4RL's ``REF_MIN_SCORE`` / ``REF_MAX_SCORE``.

The claims suite's tasks have no D4RL counterpart; their references are measured here
(docs/results/claims_cpu/README.md): random = a uniform-random policy's mean return over 100
seeded episodes, expert = the shipped ``expert`` behaviour snapshot's over 50 episodes with
stochastic actions, as it collects data."""

CANONICAL_GYM_IDS: dict[str, str] = {
    "hopper": "Hopper-v5",
    "halfcheetah": "HalfCheetah-v5",
    "walker2d": "Walker2d-v5",
    "ant": "Ant-v5",
    "pendulum": "Pendulum-v1",
    "inverteddoublependulum": "InvertedDoublePendulum-v5",
    "reacher": "Reacher-v5",
    "pusher": "Pusher-v5",
    "mountaincarcontinuous": "MountainCarContinuous-v0",
    "swimmer": "Swimmer-v5",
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


def normalized_score(
    returns: float | torch.Tensor, env: str, reference: tuple[float, float] | None = None
) -> float | torch.Tensor:
    """D4RL normalized score of ``returns`` (a number or a tensor) for ``env``.

    ``reference``: ``(random, expert)`` returns to use instead of D4RL's (e.g. a Minari
    dataset's ``ref_min_score`` / ``ref_max_score``); the scale stays D4RL's x100.
    """
    low, high = reference if reference is not None else reference_scores(env)
    return 100.0 * (returns - low) / (high - low)


def dataset_reference(metadata: dict | None) -> tuple[float, float] | None:
    """``(ref_min_score, ref_max_score)`` a dataset's metadata carries (Minari's), else ``None``.

    Examples:
        >>> dataset_reference({"ref_min_score": -20.0, "ref_max_score": 3000.0})
        (-20.0, 3000.0)
        >>> dataset_reference({"env_id": "Hopper-v5"}) is None
        True
    """
    low, high = ((metadata or {}).get(k) for k in ("ref_min_score", "ref_max_score"))
    if low is None or high is None or float(high) == float(low):
        return None
    return float(low), float(high)


def score_reference(metadata: dict | None, env: str | None) -> str | None:
    """Which reference the normalized score uses: ``"minari"`` (the dataset's own), ``"d4rl"``
    (``env``'s family has D4RL's) or ``None`` (no normalized score)."""
    if dataset_reference(metadata) is not None:
        return "minari"
    try:
        return "d4rl" if env and env_family(env) in REFERENCE_SCORES else None
    except ValueError:
        return None
