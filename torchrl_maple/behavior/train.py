"""Online SAC training of a behaviour policy, with evaluation, snapshots, checkpoints and resume.

D4RL's MuJoCo datasets (Fu et al., 2020) come from SAC agents (Haarnoja et al., 2018) trained
online: ``random`` from the initialisation, ``medium`` from a snapshot stopped at about a third of
expert return, ``expert`` from the trained agent. This loop trains one such agent on a gymnasium
env with TorchRL's ``SACLoss`` and a ``TensorDictReplayBuffer``, evaluates it every
``eval_every`` steps with *stochastic* actions (the way datasets are collected), saves the actor
as a snapshot at every evaluation, and checkpoints everything (agent, optimizers, replay data,
RNG states) atomically so that an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from tqdm.auto import tqdm

from torchrl_maple import keys as K
from torchrl_maple.behavior.agent import make_sac, sac_update
from torchrl_maple.behavior.manifest import EVALS
from torchrl_maple.behavior.policy import save_snapshot, squashed_action
from torchrl_maple.checkpoint import check_resume_config, load_checkpoint, save_checkpoint
from torchrl_maple.errors import CheckpointError, ConfigError
from torchrl_maple.evaluation import evaluate, gym_env_factory, make_eval_env
from torchrl_maple.io import atomic_write_json

log = logging.getLogger(__name__)
CHECKPOINT = "checkpoint.pt"
KIND = "behavior_sac"
"""The checkpoint kind of a behaviour-SAC run (:mod:`torchrl_maple.checkpoint`)."""


@dataclasses.dataclass
class SACConfig:
    """Hyper-parameters of the behaviour-policy SAC (the usual MuJoCo SAC defaults)."""

    total_steps: int = 300_000  # env steps of the whole run (resumes count towards it)
    init_random_steps: int = 5_000  # uniform random actions before learning starts
    batch_size: int = 256
    utd: int = 1  # gradient updates per env step
    hidden: tuple[int, ...] = (256, 256)
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    buffer_size: int = 1_000_000
    eval_every: int = 10_000  # env steps between evaluations (each saves a snapshot)
    eval_episodes: int = 5
    checkpoint_every: int = 10_000
    seed: int = 0
    target_return: float | None = None  # the medium target (stochastic evaluation return)
    steps_after_target: int | None = None  # stop this many steps after first reaching it

    def __post_init__(self):
        positive = (
            "total_steps",
            "batch_size",
            "utd",
            "buffer_size",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
        )
        for name in positive:
            if int(getattr(self, name)) < 1:
                raise ValueError(f"SACConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.init_random_steps < 0:
            raise ValueError(
                f"SACConfig.init_random_steps must be >= 0, got {self.init_random_steps}"
            )
        self.hidden = tuple(int(h) for h in self.hidden)


class SACTrainer:
    """Train SAC on ``env_id``, writing snapshots, ``evals.json`` and a checkpoint in ``run_dir``.

    Args:
        env_id: a gymnasium id with a Box action space (``"Hopper-v5"``, ``"Pendulum-v1"``).
        cfg: the hyper-parameters.
        run_dir: where ``checkpoint.pt``, ``evals.json`` and ``snapshots/step_*.pt`` go.
        log_fn: called as ``log_fn(metrics, step)`` at every evaluation (e.g. a TorchRL logger).

    Examples:
        >>> import tempfile
        >>> cfg = SACConfig(total_steps=300, init_random_steps=100, eval_every=300,
        ...                 eval_episodes=1, hidden=(16, 16), batch_size=32)
        >>> result = SACTrainer("Pendulum-v1", cfg, tempfile.mkdtemp(), progress=False).train()
        >>> result["step"]
        300
    """

    def __init__(
        self,
        env_id: str,
        cfg: SACConfig,
        run_dir: str | Path,
        *,
        log_fn: Callable[[dict, int], None] | None = None,
        progress: bool = True,
    ):
        import gymnasium as gym

        self.env_id, self.cfg, self.run_dir = env_id, cfg, Path(run_dir)
        self.log_fn, self.progress = log_fn, progress
        self.env = gym.make(env_id)
        if not isinstance(self.env.action_space, gym.spaces.Box):
            self.env.close()
            raise ConfigError(
                "env",
                env_id,
                f"a {type(self.env.action_space).__name__} action space; SAC behaviour "
                "policies need a continuous (Box) one",
                "pick an env with continuous actions, e.g. env=Hopper-v5",
            )
        self.obs_dim = int(self.env.observation_space.shape[0])
        self.act_dim = int(self.env.action_space.shape[0])
        self.low = torch.as_tensor(self.env.action_space.low, dtype=torch.float32)
        self.high = torch.as_tensor(self.env.action_space.high, dtype=torch.float32)
        torch.manual_seed(cfg.seed)
        self.agent = make_sac(
            self.obs_dim,
            self.act_dim,
            self.low,
            self.high,
            hidden=cfg.hidden,
            gamma=cfg.gamma,
            tau=cfg.tau,
            lr=cfg.lr,
        )
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(min(cfg.buffer_size, cfg.total_steps)),
            batch_size=cfg.batch_size,
        )
        self.rng = np.random.default_rng(cfg.seed)
        self.noise = torch.Generator().manual_seed(cfg.seed + 1)
        self.step, self.episodes, self.train_time = 0, 0, 0.0
        self.evals: list[dict] = []
        self.obs = None

    # ---- acting -------------------------------------------------------------------------
    def _act(self, obs: np.ndarray) -> np.ndarray:
        if self.step < self.cfg.init_random_steps:
            return self.rng.uniform(self.low.numpy(), self.high.numpy()).astype(np.float32)
        with torch.no_grad():
            return squashed_action(
                self.agent["actor_net"],
                torch.as_tensor(obs, dtype=torch.float32),
                self.low,
                self.high,
                self.noise,
            ).numpy()

    def _env_step(self) -> None:
        if self.obs is None:
            self.obs, _ = self.env.reset(seed=self.cfg.seed + 7919 * self.episodes + self.step)
        action = self._act(self.obs)
        next_obs, reward, terminated, truncated, _ = self.env.step(action)
        self.buffer.add(
            TensorDict(
                {
                    K.OBSERVATION: torch.as_tensor(self.obs, dtype=torch.float32),
                    K.ACTION: torch.as_tensor(action),
                    K.NEXT: {
                        K.OBSERVATION: torch.as_tensor(next_obs, dtype=torch.float32),
                        K.REWARD: torch.tensor([reward], dtype=torch.float32),
                        K.TERMINATED: torch.tensor([terminated]),
                        K.DONE: torch.tensor([terminated or truncated]),
                    },
                },
                batch_size=[],
            )
        )
        self.step += 1
        if terminated or truncated:
            self.episodes += 1
            self.obs = None
        else:
            self.obs = next_obs

    # ---- evaluation and snapshots -------------------------------------------------------
    def evaluate(self) -> dict:
        """Mean and std of the return over ``eval_episodes`` stochastic-action episodes, side by
        side in a vector env (:func:`torchrl_maple.evaluation.evaluate`, seeded per step)."""
        episodes = self.cfg.eval_episodes
        env = make_eval_env(gym_env_factory(self.env_id, num_envs=episodes), prev_action=False)
        try:
            out = evaluate(
                self.agent["actor"],
                env,
                episodes,
                seed=self.cfg.seed + 100_003 + self.step,
                deterministic=False,
            )
        finally:
            env.close()
        return {
            "step": self.step,
            "return_mean": out["return"],
            "return_std": out["return_std"],
            "episode_length": float(np.mean(out["lengths"])),
            "episodes": episodes,
            "train_time_s": round(self.train_time, 1),
        }

    def _evaluate_and_snapshot(self) -> dict:
        result = self.evaluate()
        name = f"step_{self.step:08d}.pt"
        save_snapshot(
            self.run_dir / "snapshots" / name,
            self.agent["actor_net"],
            obs_dim=self.obs_dim,
            act_dim=self.act_dim,
            hidden=self.cfg.hidden,
            action_low=self.low,
            action_high=self.high,
            info={"env_id": self.env_id, "seed": self.cfg.seed, **result},
        )
        result["snapshot"] = name
        self.evals.append(result)
        config = dataclasses.asdict(self.cfg)
        record = {"env_id": self.env_id, "config": config, "evals": self.evals}
        atomic_write_json(record, self.run_dir / EVALS)
        if self.log_fn is not None:
            self.log_fn({f"eval/{k}": v for k, v in result.items() if k != "snapshot"}, self.step)
        return result

    # ---- checkpoints --------------------------------------------------------------------
    def save_checkpoint(self) -> Path:
        """Everything needed to resume: agent, optimizers, replay data, counters, RNG states."""
        n = len(self.buffer)
        state = {
            "env_id": self.env_id,
            "config": dataclasses.asdict(self.cfg),
            "step": self.step,
            "episodes": self.episodes,
            "train_time": self.train_time,
            "evals": self.evals,
            "loss": self.agent["loss"].state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.agent["optimizers"].items()},
            "buffer": self.buffer[:n].to_dict() if n else None,
            "rng": {
                "numpy": self.rng.bit_generator.state,
                "torch": torch.get_rng_state(),
                "noise": self.noise.get_state(),
            },
        }
        return save_checkpoint(self.run_dir / CHECKPOINT, KIND, state)

    def load_checkpoint(self, path: str | Path | None = None) -> bool:
        """Resume from ``path`` (default ``run_dir/checkpoint.pt``); False if there is none."""
        path = Path(path) if path is not None else self.run_dir / CHECKPOINT
        if not path.is_file():
            return False
        state = load_checkpoint(path, KIND)
        if state["env_id"] != self.env_id:
            raise CheckpointError(
                path, f"is for {state['env_id']}, not {self.env_id}", "use another run_dir"
            )
        check_resume_config(  # strict: only a larger total_steps may change
            state["config"],
            dataclasses.asdict(self.cfg),
            checkpoint_epoch=int(state["step"]),
            epochs_key="total_steps",
            safe=(),
            path=path,
        )
        self.agent["loss"].load_state_dict(state["loss"])
        for k, opt in self.agent["optimizers"].items():
            opt.load_state_dict(state["optimizers"][k])
        if state["buffer"] is not None:
            data = TensorDict(state["buffer"], batch_size=[])
            data.auto_batch_size_(batch_dims=1)
            self.buffer.extend(data)
        self.step, self.episodes = state["step"], state["episodes"]
        self.train_time, self.evals = state["train_time"], state["evals"]
        self.rng.bit_generator.state = state["rng"]["numpy"]
        torch.set_rng_state(state["rng"]["torch"])
        self.noise.set_state(state["rng"]["noise"])
        self.obs = None  # the env restarts with a fresh episode
        log.info("resumed %s at step %d from %s", self.env_id, self.step, path)
        return True

    def _done_after_target(self) -> bool:
        cfg = self.cfg
        if cfg.target_return is None or cfg.steps_after_target is None:
            return False
        reached = [e["step"] for e in self.evals if e["return_mean"] >= cfg.target_return]
        return bool(reached) and self.step >= reached[0] + cfg.steps_after_target

    # ---- the loop -----------------------------------------------------------------------
    def train(self, *, resume: bool = True, stop_at: int | None = None) -> dict:
        """Run until ``cfg.total_steps`` env steps (or ``stop_at``, to simulate an interruption).

        Evaluates (and snapshots) at step 0 (the random initialisation) and every
        ``eval_every`` steps; checkpoints every ``checkpoint_every`` steps and at the end.
        Returns ``{"step", "evals", "best", "train_time_s", "resumed_from"}``.
        """
        cfg = self.cfg
        resumed_from = self.step if resume and self.load_checkpoint() else None
        end = min(cfg.total_steps, stop_at if stop_at is not None else cfg.total_steps)
        if not self.evals:
            self._evaluate_and_snapshot()
        bar = tqdm(
            total=end,
            initial=self.step,
            desc=f"SAC {self.env_id}",
            disable=not self.progress,
            mininterval=2.0,
            dynamic_ncols=True,
        )
        losses: dict = {}
        while self.step < end:
            t0 = time.perf_counter()
            self._env_step()
            if self.step >= max(cfg.init_random_steps, cfg.batch_size):
                for _ in range(cfg.utd):
                    losses = sac_update(self.agent, self.buffer.sample())
            self.train_time += time.perf_counter() - t0
            bar.update(1)
            if self.step % cfg.eval_every == 0:
                result = self._evaluate_and_snapshot()
                bar.set_postfix(
                    ret=f"{result['return_mean']:.0f}",
                    sps=f"{self.step / max(self.train_time, 1e-9):.0f}",
                )
                if self.log_fn is not None and losses:
                    self.log_fn({f"train/{k}": v.item() for k, v in losses.items()}, self.step)
            if self.step % cfg.checkpoint_every == 0 or self.step == end:
                self.save_checkpoint()
            if self.step % cfg.eval_every == 0 and self._done_after_target():
                self.save_checkpoint()
                break
        bar.close()
        best = max(self.evals, key=lambda e: e["return_mean"])
        return {
            "step": self.step,
            "evals": self.evals,
            "best": best,
            "train_time_s": self.train_time,
            "resumed_from": resumed_from,
        }
