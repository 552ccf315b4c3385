"""The offline model-based trainer of MAPLE and MOPO (paper Algorithm 1, App. B), a TorchRL
``Trainer`` (:class:`~torchrl_maple.trainers.OfflineTrainer`).

Each epoch: one rollout round -- a TorchRL ``Collector`` over the model env
(``frames_per_batch = N * H``, reset at each round) imagines ``rollout_batch_size`` segments of
``H`` steps from start states the env draws uniformly from the offline data (with that step's
stored recurrent states and previous action) -- pushed into a FIFO model pool
(``batch_process``) -> ``steps_per_epoch`` SAC updates on batches of segments, a ``real_ratio``
share of them offline (``process_optim_batch``, TorchRL's optimisation stepper, ``SoftUpdate``
of the target critics on ``post_optim``) -> hidden-state refresh, evaluation, logging and
checkpoints on their named stages (:mod:`torchrl_maple.trainers.hooks`).

Without context extractors (MOPO) imagined steps are flattened into one-step segments and a
batch counts transitions, as MOPO's SAC does.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from torchrl_maple import keys as K
from torchrl_maple.data import make_fifo_buffer, make_segment_buffer, make_segments, segment_steps
from torchrl_maple.data.d4rl_io import OfflineDataset
from torchrl_maple.envs.model_env import add_valid_mask
from torchrl_maple.modules.mixed_precision import mixed_precision_policy
from torchrl_maple.objectives.sequence_sac import SequenceSACLoss
from torchrl_maple.ranges import number_in, positive_int
from torchrl_maple.trainers.base import OfflineTrainer
from torchrl_maple.world_model.training import make_adam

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
    """SAC-over-segments settings; defaults are the paper's (App. B.3, reference-notes §4).

    The trainer's own settings, as :class:`~torchrl_maple.configs.MapleTrainerConfig` and the
    model env's H give them (:func:`~torchrl_maple.configs.build_maple_trainer`); the discount,
    alpha and the target entropy belong to the loss
    (:class:`~torchrl_maple.configs.SequenceSACLossConfig`)."""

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
    """Adam's learning rate of the actor, the critics and alpha."""
    tau: float = 5e-3
    """Soft update of the target critics (the discount and alpha are the loss's)."""
    steps_per_epoch: int = 1000
    epochs: int = 1000
    seed: int = 0

    def __post_init__(self) -> None:
        positive_int("MapleConfig.horizon", self.horizon)
        check_schedule(self, lambda name: f"MapleConfig.{name}")


SCHEDULE_INTS = ("rollout_batch_size", "model_pool_size", "batch_size", "steps_per_epoch", "epochs")
"""The schedule's counts: integers ``>= 1``."""


def check_schedule(settings, key) -> None:
    """The one check of the schedule's values, for :class:`MapleConfig` and the typed
    :class:`~torchrl_maple.configs.MapleTrainerConfig`; ``key(name)`` names a field in errors."""
    for name in SCHEDULE_INTS:
        positive_int(key(name), getattr(settings, name))
    number_in(key("real_ratio"), settings.real_ratio, 0.0, 1.0)
    number_in(key("lr"), settings.lr, 0.0, open_low=True)
    number_in(key("tau"), settings.tau, 0.0, 1.0, open_low=True)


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


class MapleTrainer(OfflineTrainer):
    """MAPLE (with context extractors) or MOPO (without) on TorchRL's ``Trainer``.

    Args:
        dataset: the offline data (``read_d4rl`` or ``collect_dataset``).
        model_env: the model env from :func:`~torchrl_maple.envs.make_model_env` with
            ``batch_size=config.rollout_batch_size`` and ``recurrent_states=loss.recurrent_states``
            (``None`` only when ``real_ratio == 1``: offline SAC over segments).
        loss: a :class:`SequenceSACLoss` (:func:`~torchrl_maple.objectives.make_maple_loss`).
        config: a :class:`MapleConfig`.
        hooks: hook objects (:mod:`torchrl_maple.trainers.hooks`), registered in order on their
            named stages; more with ``add_hook`` or ``register_op(stage, op)``.
        output_dir: where ``summary.json`` goes.
        progress: show a tqdm bar over epochs.
    """

    kind = "maple"
    collect_phase, update_phase = "model_rollouts", "sac_updates"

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
        self.config = cfg = config or MapleConfig()
        if model_env is None and cfg.real_ratio < 1.0:
            raise ValueError("a model_env is needed unless real_ratio == 1.0 (offline-only SAC)")
        torch.manual_seed(cfg.seed)
        if model_env is not None:
            _check_model_env(model_env, loss, cfg)
            model_env.set_seed(cfg.seed)
        # everything on the loss's device: offline data, hidden states, replay storages
        self.device = device = loss.sac.log_alpha.device
        self.dataset, self.model_env, self.data = dataset, model_env, dataset.data.to(device)
        self.recurrent = loss.recurrent
        self.extractors = [loss.policy_context, loss.value_context] if self.recurrent else []
        self.hidden_keys = [e.hidden_key for e in self.extractors]
        self.hidden = {
            e.hidden_key: torch.zeros(len(dataset), *e.hidden_shape, device=device)
            for e in self.extractors
        }
        self.segment_len = cfg.horizon if self.recurrent else 1
        self.n_real = int(round(cfg.batch_size * cfg.real_ratio))
        self.n_model = cfg.batch_size - self.n_real
        self.offline_segments = make_segments(self.data, self.segment_len)
        self.offline_buffer = make_segment_buffer(
            self.offline_segments, max(self.n_real, 1), device=device
        )
        pool = cfg.model_pool_size * (1 if self.recurrent else cfg.horizon)
        self.model_pool = make_fifo_buffer(pool, max(self.n_model, 1), device=device)
        groups = [{"params": p, "name": k} for k, p in loss.parameter_groups().items()]
        frames = cfg.rollout_batch_size * cfg.horizon
        super().__init__(
            loss_module=loss,
            optimizer=make_adam(groups, cfg.lr, loss.sac.log_alpha.device),  # fused Adam
            sample_batch=self.sample_batch,
            epochs=cfg.epochs,
            steps_per_epoch=cfg.steps_per_epoch,
            collector=self._make_collector(loss, frames) if self.n_model else None,
            frames_per_epoch=frames if self.n_model else 1,
            target_net_updater=loss.make_target_updater(cfg.tau),
            policy=loss.policy,
            output_dir=output_dir,
            progress=progress,
            name="maple" if self.recurrent else "mopo",
        )
        self.loss = loss
        self.policy_recurrent_states = loss.policy_recurrent_states
        self.phase_seconds["hidden_refresh"] = 0.0
        if self.n_model:
            self.register_op("batch_process", self._rollout_to_pool)
        self.register_op("post_optim_complete_log", self._record_q_value)
        for hook in hooks:
            self.add_hook(hook)

    def _make_collector(self, loss: SequenceSACLoss, frames: int) -> Collector:
        """One batch = one rollout round ``[N, H]``: fresh starts at every round, sampled
        actions, no reset of finished rows (``valid`` masks them)."""
        precision = getattr(self.model_env, "precision", "fp32")
        return Collector(
            self.model_env,
            mixed_precision_policy(loss.policy, precision, self.model_env.device),  # bf16 products
            frames_per_batch=frames,
            total_frames=-1,
            reset_at_each_iter=True,
            exploration_type=ExplorationType.RANDOM,
            # never add InitTracker/primers: the env writes is_init=False itself, and an
            # InitTracker would reset the stored non-zero recurrent start states to zero
            auto_register_policy_transforms=False,
            track_traj_ids=False,  # one segment per row: no trajectory ids to keep
        )

    # ------------------------------------------------------------------ data
    def refresh_hidden_states(self) -> None:
        """Re-infer both extractors' states over the offline data (App. B.2.3); the model env
        draws its start states with them from now on."""
        t0 = time.perf_counter()
        for extractor in self.extractors:
            hidden = offline_hidden_states(extractor, self.data)
            self.hidden[extractor.hidden_key] = hidden
            if self.model_env is not None:
                self.model_env.set_start_states(extractor.hidden_key, hidden)
        self.phase_seconds["hidden_refresh"] += time.perf_counter() - t0

    def rollout_round(self) -> TensorDictBase:
        """One round of imagined rollouts (the collector's next batch) into the model pool;
        returns the rollout ``[N, H]`` with ``valid``."""
        t0 = time.perf_counter()
        batch = self._rollout_to_pool(self.collector.next())
        self.phase_seconds["model_rollouts"] += time.perf_counter() - t0
        return batch

    def _rollout_to_pool(self, rollout: TensorDictBase) -> TensorDictBase:
        rollout = add_valid_mask(rollout)
        self.model_pool.extend(self.rollout_segments(rollout))
        valid = rollout[K.VALID]
        self.metrics["rollout/valid_fraction"] = valid.float().mean().item()
        self.metrics["rollout/reward"] = rollout[K.NEXT_REWARD].squeeze(-1)[valid].mean().item()
        penalty = rollout[K.NEXT, K.PENALTY].squeeze(-1)[valid]
        self.metrics["rollout/penalty"] = penalty.mean().item()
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
        """One gradient step of every part (actor + phi_p, critics + phi_v, alpha) and the
        target update: what one step of ``train()`` does (TorchRL's stepper)."""
        out = self.optimization_stepper.step(self, batch)
        self._post_optim_hook()
        return out.detach()

    def _record_q_value(self, optim_steps: int, average_losses) -> None:
        self.metrics["train/q_value"] = self.loss.q_value(self.sample_batch()).item()

    # ------------------------------------------------------------------ state
    def checkpoint_state(self) -> dict:
        state = super().checkpoint_state()
        gen = getattr(self.model_env, "generator", None) if self.model_env is not None else None
        state["rng"]["env"] = gen.get_state() if gen is not None else None
        state["config"] = asdict(self.config)
        return state

    def restore(self, state: dict, path: str = "checkpoint") -> None:
        super().restore(state, path)
        gen = getattr(self.model_env, "generator", None) if self.model_env is not None else None
        if gen is not None and state["rng"].get("env") is not None:
            gen.set_state(state["rng"]["env"])
        if self.recurrent:
            self.refresh_hidden_states()  # the stored states of the restored GRUs

    def summary(self) -> dict:
        return {**super().summary(), "config": asdict(self.config)}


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
