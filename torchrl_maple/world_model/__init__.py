"""The world model: MAPLE's dynamics ensemble, its loss, its training, its file and its resume.

* :mod:`~torchrl_maple.world_model.ensemble` -- ``[E, B, F]`` vectorised linear layers and MLP;
* :mod:`~torchrl_maple.world_model.gaussian` -- the Gaussian ensemble over ``[r, s' - s]`` and
  its TensorDict wrapper;
* :mod:`~torchrl_maple.world_model.loss` -- the Gaussian NLL as a TorchRL ``LossModule``;
* :mod:`~torchrl_maple.world_model.training` -- training with early stopping and elites;
* :mod:`~torchrl_maple.world_model.file_format` -- the world-model file (save, load, checks);
* :mod:`~torchrl_maple.world_model.resume` -- the training state a killed run resumes from.
"""

from torchrl_maple.world_model.ensemble import EnsembleLinear, EnsembleMLP
from torchrl_maple.world_model.file_format import (
    check_world_model_file,
    dataset_fingerprint,
    load_world_model,
    read_world_model_file,
    save_world_model,
)
from torchrl_maple.world_model.gaussian import (
    GaussianEnsemble,
    default_num_elites,
    ensemble_td_module,
)
from torchrl_maple.world_model.loss import DynamicsLoss, dynamics_targets, gaussian_nll
from torchrl_maple.world_model.resume import TrainingCheckpoint, training_checkpoint_path
from torchrl_maple.world_model.training import holdout_mse, make_adam, train_world_model

__all__ = [
    "DynamicsLoss",
    "EnsembleLinear",
    "EnsembleMLP",
    "GaussianEnsemble",
    "TrainingCheckpoint",
    "check_world_model_file",
    "dataset_fingerprint",
    "default_num_elites",
    "dynamics_targets",
    "ensemble_td_module",
    "gaussian_nll",
    "holdout_mse",
    "load_world_model",
    "make_adam",
    "read_world_model_file",
    "save_world_model",
    "train_world_model",
    "training_checkpoint_path",
]
