"""The offline model-based trainer of MAPLE and MOPO (paper Algorithm 1, App. B).

Each epoch: (hooks) -> one rollout round of ``rollout_batch_size`` imagined segments of ``H``
steps from start states drawn uniformly from the offline data (with that step's stored recurrent
states and previous action), pushed into a FIFO model pool -> ``steps_per_epoch`` SAC updates on
batches of segments, a ``real_ratio`` share of them offline -> (hooks: evaluation, logging,
checkpoints). Penalty, termination, hidden-state refresh, evaluation, logging and checkpoints are
hooks (:mod:`torchrl_maple.trainers.hooks`) that a user adds, removes or writes.

Without context extractors (MOPO) imagined steps are flattened into one-step segments and a
batch counts transitions, as MOPO's SAC does.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm.auto import tqdm

from torchrl_maple import keys as K
from torchrl_maple.data import make_fifo_buffer, make_segment_buffer, make_segments, segment_steps
from torchrl_maple.data.d4rl_io import OfflineDataset
from torchrl_maple.io import atomic_write_json
from torchrl_maple.objectives.sequence_sac import SequenceSACLoss

STEP_KEYS = (
    K.OBSERVATION,
    K.ACTION,
    K.PREV_ACTION,
    K.VALID,
    K.NEXT_OBSERVATION,
    K.NEXT_REWARD,
    K.NEXT_TERMINATED,
    K.NEXT_DONE,
)
"""The per-step keys kept in segments (offline and imagined)."""


@dataclass
class MapleConfig:
    """SAC-over-segments settings; defaults are the paper's (App. B.3, reference-notes §4)."""

    horizon: int = 10
    """Rollout length H, also the segment length of MAPLE's batches."""
    rollout_batch_size: int = 50_000
    """Start states per rollout round (one round per epoch)."""
    model_pool_size: int = 250_000
    """FIFO pool capacity in imagined segments (5 rounds)."""
    batch_size: int = 256
    """Segments per SAC batch (MOPO: transitions)."""
    real_ratio: float = 0.05
    """Share of the batch drawn from the offline data."""
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 5e-3
    alpha_init: float = 1.0
    target_entropy: float | None = None
    """``None``: ``-action_dim``."""
    steps_per_epoch: int = 1000
    epochs: int = 1000
    seed: int = 0

    def __post_init__(self) -> None:
        for name in (
            "horizon",
            "rollout_batch_size",
            "model_pool_size",
            "batch_size",
            "steps_per_epoch",
            "epochs",
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"MapleConfig.{name} must be a positive int, got {value!r}")
        if not 0.0 <= self.real_ratio <= 1.0:
            raise ValueError(f"MapleConfig.real_ratio must be in [0, 1], got {self.real_ratio}")
        if self.lr <= 0 or not 0 < self.tau <= 1:
            raise ValueError(f"need lr > 0 and 0 < tau <= 1, got {self.lr}, {self.tau}")


@torch.no_grad()
def offline_hidden_states(extractor, data: TensorDictBase, chunk_rows: int = 1_000_000):
    """The extractor's recurrent state *before* each offline step, from zero at each start.

    Returns ``[N, 1, hidden]``: trajectories are padded to ``[T, L]`` and run through the GRU
    (chunks of about ``chunk_rows`` padded steps).
    """
    episode = data[K.EPISODE]
    n = episode.shape[0]
    lengths = torch.bincount(episode)
    rank = torch.arange(n, device=episode.device) - (torch.cumsum(lengths, 0) - lengths)[episode]
    n_traj, max_len = lengths.numel(), int(lengths.max())
    x = torch.cat([data[K.OBSERVATION], data[K.PREV_ACTION]], -1)
    padded = x.new_zeros(n_traj, max_len, x.shape[-1])
    padded[episode, rank] = x
    gru = extractor.gru_module.gru
    per_chunk = max(1, chunk_rows // max_len)
    before = []
    for start in range(0, n_traj, per_chunk):
        y, _ = gru(padded[start : start + per_chunk])  # [c, L, hidden]: the state after each step
        before.append(torch.cat([torch.zeros_like(y[:, :1]), y[:, :-1]], 1))
    return torch.cat(before)[episode, rank].unsqueeze(1)


class MapleTrainer:
    """Composes data, model env, sequence-SAC loss, buffers, optimizers and hooks.

    Args:
        dataset: the offline data (``read_d4rl`` or ``collect_dataset``).
        model_env: an :class:`~torchrl_maple.envs.EnsembleModelEnv` (``None`` only when
            ``real_ratio == 1``: offline SAC over segments).
        loss: a :class:`SequenceSACLoss` (with extractors: MAPLE; without: MOPO).
        config: a :class:`MapleConfig`.
        hooks: objects with any of the methods ``on_train_start(trainer)``,
            ``pre_epoch(trainer)``, ``post_rollout(trainer, rollout) -> rollout``,
            ``post_epoch(trainer, metrics)``, ``on_train_end(trainer)``; run in the order
            of their ``priority`` attribute (default 50).
        output_dir: where ``summary.json`` (and the checkpoint hook's files) go.
        progress: show a tqdm bar over epochs.
    """

    def __init__(
        self,
        dataset: OfflineDataset,
        model_env,
        loss: SequenceSACLoss,
        config: MapleConfig | None = None,
        *,
        hooks: Iterable = (),
        output_dir: str | None = None,
        progress: bool = True,
    ):
        self.config = config or MapleConfig()
        cfg = self.config
        if model_env is None and cfg.real_ratio < 1.0:
            raise ValueError("a model_env is needed unless real_ratio == 1.0 (offline-only SAC)")
        torch.manual_seed(cfg.seed)
        if model_env is not None:
            _check_model_env(model_env, loss, cfg)
            model_env.set_seed(cfg.seed)
        self.dataset, self.model_env, self.loss = dataset, model_env, loss
        self.data = dataset.data
        self.recurrent = loss.recurrent
        self.extractors = [loss.policy_context, loss.value_context] if self.recurrent else []
        self.hidden_keys = [e.hidden_key for e in self.extractors]
        self.hidden = {
            e.hidden_key: torch.zeros(len(dataset), *e.hidden_shape) for e in self.extractors
        }
        self.segment_len = cfg.horizon if self.recurrent else 1
        self.n_real = int(round(cfg.batch_size * cfg.real_ratio))
        self.n_model = cfg.batch_size - self.n_real
        segments = make_segments(self.data, self.segment_len)
        self.offline_segments = segments
        self.offline_buffer = make_segment_buffer(segments, max(self.n_real, 1))
        pool = cfg.model_pool_size * (1 if self.recurrent else cfg.horizon)
        self.model_pool = make_fifo_buffer(pool, max(self.n_model, 1))
        groups = loss.parameter_groups()
        self.optimizers = {
            name: torch.optim.Adam(params, lr=cfg.lr) for name, params in groups.items()
        }
        self.target_updater = loss.make_target_updater(cfg.tau)
        actor = loss.sac.actor_network
        self.policy = TensorDictSequential(loss.policy_context, actor) if self.recurrent else actor
        self.policy_hidden_shapes = (
            {loss.policy_context.hidden_key: loss.policy_context.hidden_shape}
            if self.recurrent
            else {}
        )
        self.hooks: list = []
        for hook in hooks:
            self.register_hook(hook)
        self.output_dir = output_dir
        self.progress = progress
        self.epoch = 0
        self.history: list[dict] = []
        self.phase_seconds = {
            "model_rollouts": 0.0,
            "sac_updates": 0.0,
            "evaluation": 0.0,
            "hidden_refresh": 0.0,
        }

    # ------------------------------------------------------------------ hooks
    def register_hook(self, hook) -> None:
        """Add ``hook``; hooks run in order of ``hook.priority`` (lower first, default 50)."""
        self.hooks.append(hook)
        self.hooks.sort(key=lambda h: getattr(h, "priority", 50))

    def remove_hook(self, kind: type | str) -> None:
        """Remove every hook of class ``kind`` (a type or its name)."""
        name = kind if isinstance(kind, str) else kind.__name__
        self.hooks = [h for h in self.hooks if type(h).__name__ != name]

    def get_hook(self, kind: type):
        return next((h for h in self.hooks if isinstance(h, kind)), None)

    def _call(self, stage: str, *args):
        out = args[0] if args else None
        for hook in self.hooks:
            fn = getattr(hook, stage, None)
            if fn is not None:
                result = fn(self, *args)
                if stage == "post_rollout" and result is not None:
                    args = (result,)
                    out = result
        return out

    # ------------------------------------------------------------------ data
    def refresh_hidden_states(self) -> None:
        """Re-infer both extractors' states over the offline data (App. B.2.3)."""
        t0 = time.perf_counter()
        for extractor in self.extractors:
            hidden = offline_hidden_states(extractor, self.data)
            self.hidden[extractor.hidden_key] = hidden
            if self.model_env is not None:
                self.model_env.set_start_states(extractor.hidden_key, hidden)
        self.phase_seconds["hidden_refresh"] += time.perf_counter() - t0

    def rollout_round(self) -> TensorDictBase:
        """One round of imagined rollouts into the model pool; returns the rollout ``[N, H]``.

        The model env draws its ``N`` start states (with their stored recurrent states and
        previous actions) and owns the penalty, the termination rule and the state bounds.
        """
        from torchrl_maple.envs import imagine

        t0 = time.perf_counter()
        with set_exploration_type(ExplorationType.RANDOM):
            rollout = imagine(self.model_env, None, self.policy, self.config.horizon)
        self.model_pool.extend(self.rollout_segments(rollout))
        self.phase_seconds["model_rollouts"] += time.perf_counter() - t0
        return rollout

    def rollout_segments(self, rollout: TensorDictBase) -> TensorDict:
        """Imagined ``[N, H]`` -> pool entries: one segment per row with its start states
        (MAPLE), or the valid steps as one-step segments (MOPO)."""
        if self.recurrent:
            steps = rollout.select(*STEP_KEYS)
            starts = {k: rollout[k][:, 0] for k in self.hidden_keys}
            return TensorDict({"steps": steps, **starts}, batch_size=[steps.shape[0]])
        flat = rollout.select(*STEP_KEYS)[rollout[K.VALID]]
        return TensorDict({"steps": flat.unsqueeze(1)}, batch_size=[flat.shape[0]])

    def sample_batch(self) -> TensorDict:
        """A batch of segments ``[B, T]``: ``n_real`` offline, the rest from the model pool."""
        parts = []
        if self.n_real:
            seg = self.offline_buffer.sample(self.n_real)
            start = seg[K.SEGMENT_START]
            for key in self.hidden_keys:
                seg[key] = self.hidden[key][start]
            parts.append(segment_steps(seg, self.hidden_keys).select(*STEP_KEYS, *self.hidden_keys))
        if self.n_model:
            if len(self.model_pool) == 0:
                raise RuntimeError("the model pool is empty: run rollout_round() first")
            seg = self.model_pool.sample(self.n_model)
            parts.append(segment_steps(seg, self.hidden_keys).select(*STEP_KEYS, *self.hidden_keys))
        return torch.cat(parts, 0)

    # ------------------------------------------------------------------ learning
    def update(self, batch: TensorDictBase) -> TensorDict:
        """One gradient step of every part (actor + phi_p, critics + phi_v, alpha)."""
        out = self.loss(batch)
        total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
        for opt in self.optimizers.values():
            opt.zero_grad(set_to_none=True)
        total.backward()
        for opt in self.optimizers.values():
            opt.step()
        self.target_updater.step()
        return out.detach()

    def train_epoch(self) -> dict:
        t0 = time.perf_counter()
        totals = None
        for _ in range(self.config.steps_per_epoch):
            out = self.update(self.sample_batch())
            totals = out if totals is None else totals + out
        metrics = {f"train/{k}": v.item() / self.config.steps_per_epoch for k, v in totals.items()}
        metrics["train/q_value"] = self.loss.q_value(self.sample_batch()).item()
        self.phase_seconds["sac_updates"] += time.perf_counter() - t0
        return metrics

    def train(self) -> dict:
        """Run epochs ``self.epoch .. config.epochs``; returns the summary (also written)."""
        self._call("on_train_start")
        name = "maple" if self.recurrent else "mopo"
        bar = tqdm(
            total=self.config.epochs,
            initial=self.epoch,
            desc=name,
            unit="epoch",
            disable=not self.progress,
        )
        while self.epoch < self.config.epochs:
            self._call("pre_epoch")
            metrics = {"epoch": self.epoch + 1}
            if self.n_model:
                rollout = self.rollout_round()
                valid = rollout[K.VALID]
                metrics["rollout/valid_fraction"] = valid.float().mean().item()
                metrics["rollout/reward"] = rollout[K.NEXT_REWARD].squeeze(-1)[valid].mean().item()
                penalty = rollout[K.NEXT, K.PENALTY].squeeze(-1)[valid]
                metrics["rollout/penalty"] = penalty.mean().item()
            metrics.update(self.train_epoch())
            self.epoch += 1
            self._call("post_epoch", metrics)
            self.history.append(metrics)
            bar.update(1)
            bar.set_postfix(_postfix(metrics), refresh=False)
        bar.close()
        self._call("on_train_end")
        return self.write_summary()

    # ------------------------------------------------------------------ results
    def summary(self) -> dict:
        scores = [
            (m["epoch"], m.get("eval/normalized_score"), m.get("eval/return"))
            for m in self.history
            if "eval/return" in m
        ]
        out = {
            "epochs": self.epoch,
            "config": asdict(self.config),
            "seconds": dict(self.phase_seconds),
        }
        if scores:
            best = max(scores, key=lambda s: s[2])
            out.update(
                last_return=scores[-1][2],
                last_normalized_score=scores[-1][1],
                best_return=best[2],
                best_normalized_score=best[1],
                best_epoch=best[0],
                curve=[{"epoch": e, "return": r, "normalized_score": s} for e, s, r in scores],
            )
        return out

    def write_summary(self) -> dict:
        summary = self.summary()
        if self.output_dir is not None:
            atomic_write_json(summary, os.path.join(self.output_dir, "summary.json"), indent=2)
        return summary


def _check_model_env(env, loss, cfg: MapleConfig) -> None:
    """The model env must draw ``rollout_batch_size`` starts holding the loss's recurrent states."""
    if getattr(env, "start_states", None) is None:
        raise ValueError(
            "the model env has no start states: build it with "
            "torchrl_maple.envs.make_model_env(world_model, dataset, batch_size=...)"
        )
    if tuple(env.batch_size) != (cfg.rollout_batch_size,):
        raise ValueError(
            f"the model env's batch_size {tuple(env.batch_size)} must be "
            f"(rollout_batch_size,) = ({cfg.rollout_batch_size},)"
        )
    missing = set(loss.recurrent_states) - set(getattr(env, "recurrent_states", {}))
    if missing:
        raise ValueError(
            f"the model env does not store the recurrent states {sorted(missing)}: pass "
            "recurrent_states=loss.recurrent_states to make_model_env"
        )


def _postfix(metrics: dict) -> dict:
    names = {
        "eval/return": "ret",
        "eval/normalized_score": "score",
        "rollout/penalty": "pen",
        "train/q_value": "Q",
        "train/alpha": "alpha",
    }
    return {short: f"{metrics[k]:.3g}" for k, short in names.items() if metrics.get(k) is not None}
