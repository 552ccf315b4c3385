"""Small gymnasium helpers: resolve a dataset's env name and read its dimensions."""

from __future__ import annotations

import functools

from torchrl_maple.data.scores import CANONICAL_GYM_IDS, env_family
from torchrl_maple.errors import UnknownNameError


def resolve_gym_id(name: str) -> str:
    """A gymnasium id for ``name``: itself if registered, else its family's v5 env.

    ``"hopper-medium-v2" -> "Hopper-v5"``; a clear error when neither exists.
    """
    import gymnasium as gym

    if name in gym.envs.registry:
        return name
    family = env_family(name) if isinstance(name, str) and name.strip() else ""
    if family in CANONICAL_GYM_IDS:
        return CANONICAL_GYM_IDS[family]
    raise UnknownNameError(
        "env",
        name,
        f"not a registered gymnasium id, and its family {family!r} has no canonical env",
        "pass a registered gymnasium id such as HalfCheetah-v5, Hopper-v5 or Walker2d-v5",
    )


@functools.lru_cache(maxsize=64)
def env_dims(name: str) -> tuple[int, int]:
    """(observation dim, action dim) of the gymnasium env standing for ``name``."""
    import gymnasium as gym

    env = gym.make(resolve_gym_id(name))
    try:
        obs_dim = int(env.observation_space.shape[0])
        act_dim = int(env.action_space.shape[0])
    finally:
        env.close()
    return obs_dim, act_dim


def package_versions() -> dict[str, str]:
    """Versions of the packages a dataset or model depends on, for metadata."""
    from importlib import metadata

    names = ["torchrl_maple", "torch", "torchrl", "tensordict", "gymnasium", "mujoco", "h5py"]
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions
