"""Dataset statistics: normalisation, state bounds for model rollouts, and behaviour returns."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from tensordict import TensorDict

from torchrl_maple import keys as K


@dataclass
class DatasetStats:
    """Per-dimension statistics of an offline dataset (all tensors are float32, on CPU)."""

    obs_mean: torch.Tensor
    obs_std: torch.Tensor
    action_mean: torch.Tensor
    action_std: torch.Tensor
    obs_min: torch.Tensor
    """Per-dimension lower bound over observations and next observations."""
    obs_max: torch.Tensor
    reward_min: float
    reward_max: float
    n_transitions: int
    n_trajectories: int
    return_mean: float
    return_min: float
    return_max: float

    def to_dict(self) -> dict:
        """A JSON-ready dict (tensors become lists)."""
        out = asdict(self)
        return {k: v.tolist() if torch.is_tensor(v) else v for k, v in out.items()}


def trajectory_returns(data: TensorDict) -> torch.Tensor:
    """Undiscounted return of each trajectory, ``[T]``, ordered by episode id."""
    episode = data[K.EPISODE]
    n_traj = int(episode.max()) + 1
    reward = data[K.NEXT_REWARD].reshape(-1).double()
    return torch.zeros(n_traj, dtype=torch.float64).index_add_(0, episode, reward).float()


def compute_stats(data: TensorDict) -> DatasetStats:
    """Statistics of a flat transition TensorDict as produced by ``read_d4rl``."""
    obs = data[K.OBSERVATION].float()
    next_obs = data[K.NEXT_OBSERVATION].float()
    action = data[K.ACTION].float()
    reward = data[K.NEXT_REWARD].float()
    all_obs = torch.cat([obs, next_obs])
    returns = trajectory_returns(data)
    return DatasetStats(
        obs_mean=obs.mean(0),
        obs_std=obs.std(0, unbiased=False),
        action_mean=action.mean(0),
        action_std=action.std(0, unbiased=False),
        obs_min=all_obs.min(0).values,
        obs_max=all_obs.max(0).values,
        reward_min=reward.min().item(),
        reward_max=reward.max().item(),
        n_transitions=obs.shape[0],
        n_trajectories=returns.numel(),
        return_mean=returns.mean().item(),
        return_min=returns.min().item(),
        return_max=returns.max().item(),
    )
