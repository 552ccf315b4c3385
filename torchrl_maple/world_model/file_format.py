"""Save and load a trained world model as one file: weights, normaliser, elites, config and a
fingerprint of the dataset it was trained on (a ``world_model`` checkpoint of the one format,
:mod:`torchrl_maple.checkpoint`)."""

from __future__ import annotations

import hashlib
import logging
import os

from torchrl_maple import keys as K
from torchrl_maple.checkpoint import load_checkpoint, save_checkpoint
from torchrl_maple.errors import CheckpointError, CheckpointNotFoundError, ConfigError
from torchrl_maple.world_model.gaussian import GaussianEnsemble

KIND = "world_model"
"""The checkpoint kind of world-model files (:mod:`torchrl_maple.checkpoint`)."""
log = logging.getLogger(__name__)


def dataset_fingerprint(dataset) -> dict:
    """Env id, dims, size and a SHA-256 of the transitions (observation, action, next, reward)."""
    data = dataset.data
    digest = hashlib.sha256()
    for key in (K.OBSERVATION, K.ACTION, K.NEXT_OBSERVATION, K.NEXT_REWARD):
        digest.update(data[key].float().contiguous().numpy().tobytes())
    return {
        "env_id": dataset.metadata.get("env_id"),
        "obs_dim": dataset.observation_dim,
        "act_dim": dataset.action_dim,
        "n_transitions": len(dataset),
        "sha256": digest.hexdigest(),
    }


def save_world_model(
    path,
    model: GaussianEnsemble,
    dataset=None,
    config: dict | None = None,
    report: dict | None = None,
) -> str:
    """Write ``model`` (and the fingerprint of ``dataset``, any ``config`` and the training
    ``report``) to ``path``, atomically and with a checksum."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    state = {
        "model_config": model.config(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "elites": model.elites.cpu().tolist(),
        "fingerprint": dataset_fingerprint(dataset) if dataset is not None else None,
        "config": dict(config or {}),
        "report": {k: v for k, v in (report or {}).items() if k != "history"},
    }
    save_checkpoint(path, KIND, state)
    return path


def load_world_model(
    path, dataset=None, *, strict_fingerprint: bool = False, device="cpu"
) -> GaussianEnsemble:
    """Read a file written by :func:`save_world_model`.

    With ``dataset``, its observation/action dims must match the model's (else a
    :class:`~torchrl_maple.errors.CheckpointError` naming both); a different dataset of the same
    dims logs a warning, or raises with ``strict_fingerprint=True``. A missing, unreadable or
    corrupted file (checksum) raises a ``CheckpointError`` naming the file.
    """
    path = os.fspath(path)
    payload = read_world_model_file(path)
    cfg = payload["model_config"]
    if dataset is not None:
        _check_dataset(path, cfg, payload.get("fingerprint"), dataset, strict_fingerprint)
    model = GaussianEnsemble(
        cfg["obs_dim"],
        cfg["act_dim"],
        num_members=cfg["num_members"],
        num_elites=cfg["num_elites"],
        hidden=cfg["hidden"],
        layers=cfg["layers"],
    )
    try:
        model.load_state_dict(payload["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(
            path, f"weights do not fit the saved model config ({str(err)[:200]})", _FIX
        ) from None
    model.config_saved = payload.get("config", {})
    model.report_saved = payload.get("report", {})
    return model.to(device)


_FIX = "train one with recipes/train_world_model.py or train_world_model(), or pass its path"
_MODEL_KEYS = ("obs_dim", "act_dim", "num_members", "num_elites", "hidden", "layers")


def read_world_model_file(path) -> dict:
    """The payload of a world-model file, its checksum, format and kind checked (no model is
    built).

    Raises:
        CheckpointError: naming the file when it is missing, unreadable, corrupted or not a
            world model.
    """
    if not os.path.isfile(os.fspath(path)):
        raise CheckpointNotFoundError(path, "world model file not found", _FIX)
    payload = load_checkpoint(path, KIND)
    cfg = payload.get("model_config")
    if not isinstance(cfg, dict) or any(k not in cfg for k in _MODEL_KEYS):
        raise CheckpointError(path, "the world model file lacks its model config", _FIX)
    return payload


def _check_dataset(path, cfg, fingerprint, dataset, strict) -> None:
    if (dataset.observation_dim, dataset.action_dim) != (cfg["obs_dim"], cfg["act_dim"]):
        raise CheckpointError(
            path,
            f"world model has obs_dim={cfg['obs_dim']}, act_dim={cfg['act_dim']} but the "
            f"dataset {dataset.metadata.get('env_id')!r} has obs_dim={dataset.observation_dim}, "
            f"act_dim={dataset.action_dim}",
            "train a world model on this dataset",
        )
    if fingerprint is None:
        return
    current = dataset_fingerprint(dataset)
    if current["sha256"] != fingerprint["sha256"]:
        msg = (
            f"world model {path!r} was trained on another dataset ({fingerprint['env_id']}, "
            f"{fingerprint['n_transitions']} transitions) than the one given "
            f"({current['env_id']}, {current['n_transitions']})"
        )
        if strict:
            raise ConfigError(
                "strict_fingerprint", True, msg, "pass strict_fingerprint=False to use it anyway"
            )
        log.warning(msg)


def check_world_model_file(path, dataset=None) -> dict:
    """A world model to load: exists, readable, checksum intact, and (with ``dataset``) fits
    its dims. Returns the file's payload."""
    payload = read_world_model_file(path)
    cfg = payload["model_config"]
    if dataset is not None and (dataset.observation_dim, dataset.action_dim) != (
        cfg["obs_dim"],
        cfg["act_dim"],
    ):
        raise CheckpointError(
            path,
            f"world model has obs_dim={cfg['obs_dim']}, act_dim={cfg['act_dim']}, the dataset "
            f"obs_dim={dataset.observation_dim}, act_dim={dataset.action_dim}",
            "train a world model on this dataset (leave world_model.path null)",
        )
    return payload
