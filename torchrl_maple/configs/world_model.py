"""The world model's settings (``recipes/config/world_model``): the ensemble and its training."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_maple.configs.base import SectionConfig
from torchrl_maple.configs.run import check_precision_setting
from torchrl_maple.data.checks import check_dataset_size
from torchrl_maple.errors import ConfigError
from torchrl_maple.ranges import _is_int, number_in, positive_int

__all__ = ["WorldModelTrainingConfig"]

TRAINING_KEYS = (
    "num_members",
    "num_elites",
    "hidden",
    "layers",
    "holdout_size",
    "patience",
    "max_epochs",
    "batch_size",
    "lr",
    "precision",
)
"""The settings :func:`~torchrl_maple.world_model.training.train_world_model` takes as they are."""


@dataclass
class WorldModelTrainingConfig(SectionConfig):
    """The Gaussian ensemble (MAPLE: 20 members, 14 elites, 4 x 200 SiLU; App. B.2.1) and its
    training, or a saved model to load (``path``), or the MuJoCo simulator (``oracle``).
    ``instantiate(cfg, dataset=..., out_dir=...)`` loads or trains it and returns
    ``(model, report)``."""

    num_members: int = 20
    num_elites: int | None = None
    """``None``: ``int(m / 7 * 5)``."""
    hidden: int = 200
    layers: int = 4
    holdout_size: int | None = None
    """``None``: ``min(0.2 N, 1000)``."""
    patience: int = 5
    """Epochs without any member improving before stopping."""
    max_epochs: int | None = None
    """``None``: until early stopping."""
    max_seconds: float | None = None
    """Wall-clock cap of training (``None``: none)."""
    checkpoint_seconds: float | None = 300.0
    """Training state written this often (``0``: every epoch; ``None``: never)."""
    batch_size: int = 256
    """Transitions per member per step."""
    lr: float = 1e-3
    precision: str = "auto"
    path: str | None = None
    """A saved world model to load instead of training."""
    oracle: bool = False
    """The MuJoCo simulator of ``env_id`` instead (nothing trained)."""
    env_id: str | None = None
    """The oracle's env (``None``: the dataset's)."""
    threads: int = 1
    """MuJoCo threads of the oracle."""

    _target_: str = "torchrl_maple.configs.builders._make_world_model"

    section = "world_model"

    def check(self) -> None:
        members = self.num_members
        positive_int(self.key("num_members"), members)
        elites = self.num_elites
        if elites is not None and (not _is_int(elites) or not 1 <= elites <= members):
            raise ConfigError(
                self.key("num_elites"), elites, f"must be in [1, num_members={members}]", "or null"
            )
        for name in ("hidden", "layers", "patience", "batch_size"):
            positive_int(self.key(name), getattr(self, name))
        positive_int(self.key("max_epochs"), self.max_epochs, optional=True)
        positive_int(self.key("holdout_size"), self.holdout_size, optional=True)
        number_in(self.key("lr"), self.lr, 0.0, open_low=True)
        number_in(self.key("max_seconds"), self.max_seconds, 0.0, open_low=True, optional=True)
        number_in(self.key("checkpoint_seconds"), self.checkpoint_seconds, 0.0, optional=True)
        if self.precision is not None:
            check_precision_setting(self.key("precision"), self.precision)

    def check_dataset(self, n_transitions: int, path: object = "dataset") -> None:
        """A dataset to train on holds a holdout and training data (nothing to check when a
        model is loaded)."""
        if not self.path:
            check_dataset_size(n_transitions, holdout_size=self.holdout_size, path=path)

    def training_kwargs(self) -> dict:
        """The keyword arguments of ``train_world_model`` these settings give."""
        return {name: getattr(self, name) for name in TRAINING_KEYS}
