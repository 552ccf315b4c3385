"""Train MAPLE's dynamics ensemble once, before policy learning (App. B.2.1, MOPO's recipe).

* Inputs standardised with the training split's statistics; targets ``[r, s' - s]`` raw.
* A holdout of ``min(0.2 N, 1000)`` transitions; every member trains on its own bootstrap
  resample of the rest (reshuffled each epoch), Adam (lr 1e-3), batches of 256 per member.
* After each epoch each member keeps its weights if its holdout MSE improved by more than 1%
  (relative, as the reference); training stops after ``patience`` epochs without any member
  improving (or at ``max_epochs``) and every member's best weights are restored.
* The elites are the ``k`` members of lowest holdout MSE.

``precision="bf16"`` (the default) runs the ensemble's matrix products in bfloat16 under
autocast; the master weights, Adam's state, the log-variance bounds, the NLL and its reductions,
the weight decay and the holdout MSE stay float32. Adam is PyTorch's fused single-kernel Adam
where the device supports it.

With ``checkpoint=PATH`` the training state is written there every ``checkpoint_seconds`` and
when training stops, and ``resume=True`` continues from it exactly as an uninterrupted run
would (:mod:`torchrl_maple.world_model.resume`).
"""

from __future__ import annotations

import logging
import os
import time

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from torchrl_maple import keys as K
from torchrl_maple.data.d4rl_io import OfflineDataset
from torchrl_maple.errors import ConfigError, NonFiniteError
from torchrl_maple.io import drop_csv_rows_after
from torchrl_maple.precision import (
    DEFAULT_PRECISION,
    autocast,
    check_precision,
    resolve_precision,
)
from torchrl_maple.world_model.file_format import (
    dataset_fingerprint,
    load_world_model,
    save_world_model,
)
from torchrl_maple.world_model.gaussian import GaussianEnsemble
from torchrl_maple.world_model.loss import DynamicsLoss, dynamics_targets
from torchrl_maple.world_model.resume import TrainingCheckpoint

__all__ = ["holdout_mse", "load_world_model", "save_world_model", "train_world_model"]

log = logging.getLogger(__name__)
IMPROVEMENT = 0.01
"""Relative holdout-MSE improvement that counts as "improved" (the reference's threshold)."""


def _transitions(dataset: OfflineDataset | TensorDict) -> TensorDict:
    data = dataset.data if isinstance(dataset, OfflineDataset) else dataset
    return data.select(K.OBSERVATION, K.ACTION, K.NEXT_OBSERVATION, K.NEXT_REWARD).float()


@torch.no_grad()
def holdout_mse(model: GaussianEnsemble, data: TensorDict, chunk: int = 4096) -> torch.Tensor:
    """Per-member MSE of the predicted mean on ``data`` (all dims), ``[E]``."""
    total = torch.zeros(model.num_members, device=model.input_mean.device)
    for start in range(0, data.shape[0], chunk):
        part = data[start : start + chunk]
        mean, _ = model(part[K.OBSERVATION], part[K.ACTION])
        total += (mean - dynamics_targets(part)).pow(2).sum(dim=(-2, -1))
    return total / (data.shape[0] * model.out_dim)


def _split(data: TensorDict, holdout_size: int | None, gen: torch.Generator):
    n = data.shape[0]
    n_hold = min(int(0.2 * n), 1000) if holdout_size is None else int(holdout_size)
    if not 1 <= n_hold < n:
        raise ConfigError(
            "holdout_size",
            n_hold,
            f"must be in [1, {n - 1}] for {n} transitions (dataset too small?)",
            "use a larger dataset or another holdout_size",
        )
    perm = torch.randperm(n, generator=gen)
    return data[perm[n_hold:]], data[perm[:n_hold]]


class _BestWeights:
    """Each member's best-holdout parameters, kept and restored row-wise (no member loop)."""

    def __init__(self, model: GaussianEnsemble, mse: torch.Tensor):
        self.model = model
        self.best = mse.clone()
        self.state = {k: v.detach().clone() for k, v in model.state_dict().items()}

    def update(self, mse: torch.Tensor) -> torch.Tensor:
        improved = (self.best - mse) / self.best > IMPROVEMENT
        if improved.any():
            self.best = torch.where(improved, mse, self.best)
            for name, value in self.model.state_dict().items():
                if value.dim() == 3 and value.shape[0] == self.model.num_members:  # per member
                    self.state[name][improved] = value.detach()[improved]
                elif value.is_floating_point():  # shared log-variance bounds
                    self.state[name].copy_(value.detach())
        return improved

    def restore(self) -> None:
        self.model.load_state_dict(self.state)


def train_world_model(
    dataset: OfflineDataset,
    *,
    num_members: int = 20,
    num_elites: int | None = None,
    hidden: int = 200,
    layers: int = 4,
    holdout_size: int | None = None,
    patience: int = 5,
    max_epochs: int | None = None,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    logger=None,
    progress: bool = True,
    device="cpu",
    max_seconds: float | None = None,
    precision: str = DEFAULT_PRECISION,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_seconds: float | None = 300.0,
    resume: bool = False,
) -> tuple[GaussianEnsemble, dict]:
    """Train a :class:`GaussianEnsemble` on ``dataset``; returns ``(model, report)``.

    ``report``: ``holdout_mse`` per member, ``elites``, ``holdout_mse_elites`` (their mean),
    ``target_variance`` per output dim (holdout), ``normalized_mse`` (elite MSE per dim over
    that variance, averaged), ``epochs``, ``seconds``, ``n_train``, ``n_holdout`` and
    ``history`` (holdout MSE per epoch and member, ``[epochs][E]``). ``precision``:
    ``"bf16"`` (products in bfloat16, see the module doc) or ``"fp32"``.

    ``checkpoint``: a file for the training state, written after the first epoch that ends
    ``checkpoint_seconds`` after the last write (``0``: every epoch; ``None``: only when
    training stops) and when training stops, before the best weights are restored.
    ``resume=True`` continues from it when it exists (same settings and dataset, else a
    ``ConfigError``); ``max_seconds`` then caps the seconds of all the runs together. The file
    stays: delete it once the model is saved (``make_world_model`` does).

    Examples:
        >>> from torchrl_maple.data import collect_dataset
        >>> ds = collect_dataset("Pendulum-v1", 300, progress=False)
        >>> model, report = train_world_model(ds, num_members=3, hidden=16, layers=2,
        ...                                   max_epochs=2, progress=False)
        >>> len(report["holdout_mse"]), report["epochs"]
        (3, 2)
    """
    check_precision(precision)
    if patience < 1 or batch_size < 1 or not lr > 0:
        raise ConfigError(
            "patience, batch_size, lr",
            (patience, batch_size, lr),
            "need patience >= 1, batch_size >= 1 and lr > 0",
        )
    if checkpoint_seconds is not None and not checkpoint_seconds >= 0:
        raise ConfigError(
            "checkpoint_seconds", checkpoint_seconds, "must be >= 0 or None", "e.g. 300"
        )
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    train, hold = _split(_transitions(dataset), holdout_size, gen)
    model = GaussianEnsemble(
        dataset.observation_dim,
        dataset.action_dim,
        num_members=num_members,
        num_elites=num_elites,
        hidden=hidden,
        layers=layers,
    )
    inputs = torch.cat([train[K.OBSERVATION], train[K.ACTION]], -1)
    model.set_normalizer((inputs.mean(0), inputs.std(0, unbiased=False)))
    model.to(device)
    train, hold = train.to(device), hold.to(device)
    loss_fn = DynamicsLoss(model)
    optim = make_adam(model.parameters(), lr, device)
    n_train = train.shape[0]
    boot = torch.randint(n_train, (num_members, n_train), generator=gen).to(device)
    best = _BestWeights(model, holdout_mse(model, hold))
    settings = (  # (hashes the dataset: only when there is a file to match)
        _settings(dataset, model, holdout_size, batch_size, lr, seed, precision, device)
        if checkpoint is not None
        else {}
    )
    ckpt = TrainingCheckpoint(checkpoint, checkpoint_seconds, settings)
    parts = {"model": model, "optim": optim, "best": best, "boot": boot, "gen": gen}
    run = ckpt.restore(resume, **parts)  # epoch, stale, history, seconds (of the runs before)
    if run["epoch"]:  # resumed: the epochs after the checkpoint are logged again
        log.info(
            "world model: resumed from epoch %d of %s (%.0f s trained before)",
            run["epoch"], checkpoint, run["seconds"],
        )  # fmt: skip
        drop_csv_rows_after(logger, run["epoch"], prefixes=("world_model",))
    bar = tqdm(desc="world model", disable=not progress, unit="epoch", initial=run["epoch"])

    def seconds() -> float:
        return run["seconds"] + time.perf_counter() - t0

    while run["stale"] < patience and (max_epochs is None or run["epoch"] < max_epochs):
        if max_seconds is not None and seconds() > max_seconds:
            break  # (a resumed run whose cap was reached before it was killed)
        train_loss = _train_epoch(loss_fn, optim, train, boot, batch_size, gen, precision)
        mse = holdout_mse(model, hold)
        _check_finite(run["epoch"] + 1, train_loss, mse)
        improved = best.update(mse)
        run["history"].append(mse)
        run["stale"] = 0 if improved.any() else run["stale"] + 1
        run["epoch"] += 1
        _log(logger, bar, run["epoch"], train_loss, mse, improved)
        if max_seconds is not None and seconds() > max_seconds:
            break
        ckpt.save({**run, "seconds": seconds()}, parts)
    bar.close()
    # the state training stopped in, before the best weights are restored
    ckpt.save({**run, "seconds": seconds()}, parts, final=True)
    best.restore()
    report = _finish(model, hold, run["epoch"], seconds(), n_train)
    report["history"] = torch.stack(run["history"]).tolist() if run["history"] else []
    if logger is not None:
        logger.log_scalar(
            "world_model/holdout_mse_elites", report["holdout_mse_elites"], step=run["epoch"]
        )
    return model, report


def _settings(dataset, model, holdout_size, batch_size, lr, seed, precision, device) -> dict:
    """What a checkpoint of this training must have been written with to be resumed."""
    fingerprint = dataset_fingerprint(dataset)
    return {
        "dataset_sha256": fingerprint["sha256"],
        "n_transitions": fingerprint["n_transitions"],
        **model.config(),
        "holdout_size": holdout_size,
        "batch_size": int(batch_size),
        "lr": float(lr),
        "seed": int(seed),
        "precision": resolve_precision(precision, device),
    }


def _check_finite(epoch: int, train_loss: torch.Tensor, mse: torch.Tensor) -> None:
    """Stop with an error naming the epoch when the loss or a holdout MSE is NaN or inf (never
    fall back silently to earlier or initial weights)."""
    if bool(torch.isfinite(train_loss)) and bool(torch.isfinite(mse).all()):
        return
    what = "training loss" if not bool(torch.isfinite(train_loss)) else "holdout MSE"
    members = torch.nonzero(~torch.isfinite(mse)).flatten().tolist()
    raise NonFiniteError(
        f"world-model {what} became NaN or inf at epoch {epoch}"
        + (f" (members {members})" if members else "")
        + "; training stopped (no model is returned or saved)",
        "lower world_model.lr, or check the dataset's scale (values near float32's limit)",
    )


def make_adam(params, lr: float, device="cpu") -> torch.optim.Adam:
    """Adam with PyTorch's fused kernel (one pass over all parameters; CPU and CUDA), the same
    maths as the default ``foreach`` Adam."""
    kind = torch.device(device).type
    return torch.optim.Adam(params, lr=lr, fused=kind in ("cpu", "cuda"))


def _train_epoch(loss_fn, optim, train, boot, batch_size, gen, precision="fp32") -> torch.Tensor:
    """One pass over every member's (reshuffled) bootstrap sample; mean total loss."""
    e, n = boot.shape
    order = torch.argsort(torch.rand(e, n, generator=gen), dim=1).to(boot.device)
    boot.copy_(torch.gather(boot, 1, order))
    total = torch.zeros((), device=boot.device)
    steps = 0
    for start in range(0, n, batch_size):
        idx = boot[:, start : start + batch_size]  # [E, b]
        batch = train[idx.reshape(-1)].reshape(idx.shape)  # [E, b]
        with autocast(precision, boot.device):  # forward only; backward outside autocast
            losses = loss_fn(batch)
        loss = losses["loss_nll"] + losses["loss_logvar_bounds"] + losses["loss_weight_decay"]
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        total += loss.detach()
        steps += 1
    return total / max(steps, 1)


def _log(logger, bar, epoch, train_loss, mse, improved) -> None:
    if logger is None and bar.disable:
        return
    loss, hold_mse = train_loss.item(), mse.mean().item()
    bar.update(1)
    bar.set_postfix(
        epoch=epoch, loss=f"{loss:.3f}", holdout_mse=f"{hold_mse:.4f}", improved=int(improved.sum())
    )
    if logger is not None:
        logger.log_scalar("world_model/train_loss", loss, step=epoch)
        logger.log_scalar("world_model/holdout_mse", hold_mse, step=epoch)
        logger.log_scalar("world_model/holdout_mse_best", mse.min().item(), step=epoch)


@torch.no_grad()
def _finish(
    model: GaussianEnsemble, hold: TensorDict, epochs: int, seconds: float, n_train: int
) -> dict:
    mse = holdout_mse(model, hold)
    elites = torch.argsort(mse)[: model.num_elites]
    model.set_elites(elites)
    target = dynamics_targets(hold)
    mean, _ = model(hold[K.OBSERVATION], hold[K.ACTION])
    per_dim = (mean[elites] - target).pow(2).mean(dim=(0, 1))  # [1 + do]
    variance = target.var(0, unbiased=False)
    return {
        "holdout_mse": mse.tolist(),
        "elites": elites.tolist(),
        "holdout_mse_elites": mse[elites].mean().item(),
        "holdout_mse_per_dim": per_dim.tolist(),
        "target_variance": variance.tolist(),
        "normalized_mse": (per_dim / variance.clamp_min(1e-12)).mean().item(),
        "epochs": epochs,
        "seconds": seconds,
        "n_train": n_train,
        "n_holdout": hold.shape[0],
    }
