"""PPO for Treasure Explorer's adaptable and conservative policies (paper Sec. 5.1).

"We randomly select dynamics models from the dynamic model set with the same probability for
each time, construct the environment-context extractor with a GRU-based recurrent neural network
and the adaptable policy with a multi-layer perceptron (MLP) and adopt PPO to optimize the policy
and the extractor. [...] conservative policy learning: we learn an MLP policy in the environment
but with large penalties when the agent reaches an inaccessible space."

The adaptable agent is ``ContextExtractor -> MLP`` (actor) and a second extractor ``-> MLP``
(critic); the conservative agent is a plain MLP actor and critic. Both are trained with TorchRL's
:class:`~torchrl.objectives.ClipPPOLoss` and :class:`~torchrl.objectives.value.GAE`. Rollouts
step the GRUs one step at a time (``InitTracker`` + primers on the env, hidden states stored in
the rollout); the losses recompute the contexts over ``[B, T]`` in recurrent mode from the stored
hidden state at ``t = 0`` (:meth:`TreasureAgent.annotate`), so PPO sees plain MLP modules that
read ``context``, and the policy gradient flows back into the GRU through it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs import Compose, EnvBase, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, OneHotCategorical, ProbabilisticActor, set_recurrent_mode
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_maple import keys as K
from torchrl_maple.envs.treasure import ACTION_DIM, OBSERVATION_DIM, UP, WORLDS
from torchrl_maple.modules.context import ContextExtractor

VALUE_CONTEXT = "value_context"
"""Context of the critic's own extractor (the actor's is ``keys.CONTEXT``)."""
LOGITS = "logits"


@dataclass
class PPOConfig:
    """PPO settings (one iteration = one batched rollout of ``num_envs`` episodes)."""

    num_envs: int = 512
    iterations: int = 60
    epochs: int = 4
    minibatches: int = 2
    lr: float = 3e-3
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.01
    critic_coeff: float = 0.5
    gamma: float = 1.0
    lmbda: float = 0.95
    max_grad_norm: float = 1.0
    unknown_penalty: float = 0.0
    """Subtracted from the reward of every "up" during training (the conservative policy)."""

    def __post_init__(self):
        for name in ("num_envs", "iterations", "epochs", "minibatches"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"PPOConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.minibatches > self.num_envs:
            raise ValueError(
                f"PPOConfig.minibatches ({self.minibatches}) exceeds num_envs ({self.num_envs})"
            )
        if not 0.0 < self.gamma <= 1.0 or not 0.0 <= self.lmbda <= 1.0:
            raise ValueError(
                f"need 0 < gamma <= 1 and 0 <= lmbda <= 1, got {self.gamma}, {self.lmbda}"
            )


class _CatMLP(nn.Module):
    """``MLP(concat(inputs))``."""

    def __init__(self, in_features: int, out_features: int, num_cells: Sequence[int]):
        super().__init__()
        self.mlp = MLP(
            in_features=in_features,
            out_features=out_features,
            num_cells=list(num_cells),
            activation_class=nn.Tanh,
        )

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat(inputs, -1))


class TreasureAgent(nn.Module):
    """An actor, a critic and the context extractors they read (none for an MLP agent).

    Args:
        actor: probabilistic actor writing a one-hot ``action`` and ``action_log_prob``.
        critic: module writing ``state_value``.
        extractors: context extractors run before the actor / critic (their contexts are inputs).
    """

    def __init__(
        self,
        actor: ProbabilisticActor,
        critic: TensorDictModule,
        extractors: Sequence[ContextExtractor] = (),
    ):
        super().__init__()
        self.actor = actor
        self.critic = critic
        self.extractors = nn.ModuleList(extractors)

    @property
    def recurrent(self) -> bool:
        return len(self.extractors) > 0

    def policy(self) -> TensorDictSequential:
        """Single-step acting module: every extractor (so their hidden states are stored), then the
        actor. Run it in an env from :meth:`wrap_env`."""
        return TensorDictSequential(*self.extractors, self.actor)

    def wrap_env(self, env: EnvBase) -> EnvBase:
        """Adds ``InitTracker`` and the extractors' hidden-state primers (nothing for an MLP)."""
        if not self.recurrent:
            return env
        primers = [phi.make_tensordict_primer() for phi in self.extractors]
        return TransformedEnv(env, Compose(InitTracker(), *primers))

    def annotate(self, td: TensorDictBase) -> TensorDictBase:
        """Writes ``context`` and ``("next", context)`` of every extractor over ``td [B, T]``.

        The GRU runs in recurrent mode over the ``T + 1`` observations ``o_0 .. o_T`` from the
        hidden state stored at ``t = 0``; ``next`` context at ``t`` is the context at ``t + 1``.
        Rows must be consecutive steps (a reset inside a row is honoured through ``is_init``;
        the ``next`` context of a done step is then unused, GAE masks it).
        """
        for phi in self.extractors:
            seq = _sequence(td, phi)
            with set_recurrent_mode(True):
                ctx = phi(seq).get(phi.context_key)
            td.set(phi.context_key, ctx[:, :-1])
            td.set((K.NEXT, phi.context_key), ctx[:, 1:])
        return td


def _sequence(td: TensorDictBase, phi: ContextExtractor) -> TensorDictBase:
    """``[B, T + 1]`` inputs of ``phi``: the ``T`` root steps and the last ``next`` step."""
    seq = {}
    for key in phi.in_keys:
        last = td.get((K.NEXT, key))[:, -1:]
        if key == K.IS_INIT:
            last = torch.zeros_like(last)
        seq[key] = torch.cat([td.get(key), last], 1)
    b, t = td.batch_size[:2]
    return TensorDict(seq, [b, t + 1])


def _actor(in_keys: list[str], in_features: int, num_cells: Sequence[int]) -> ProbabilisticActor:
    net = TensorDictModule(
        _CatMLP(in_features, ACTION_DIM, num_cells), in_keys=in_keys, out_keys=[LOGITS]
    )
    return ProbabilisticActor(
        net,
        in_keys=[LOGITS],
        out_keys=[K.ACTION],
        distribution_class=OneHotCategorical,
        return_log_prob=True,
        default_interaction_type=ExplorationType.RANDOM,
    )


def _critic(in_keys: list[str], in_features: int, num_cells: Sequence[int]) -> TensorDictModule:
    return TensorDictModule(
        _CatMLP(in_features, 1, num_cells), in_keys=in_keys, out_keys=["state_value"]
    )


def make_adaptable_agent(
    *, hidden_size: int = 64, context_dim: int = 16, num_cells: Sequence[int] = (64, 64)
) -> TreasureAgent:
    """GRU context extractor + MLP policy ``pi(a | o, z)``; the critic has its own extractor."""
    phi = ContextExtractor(
        OBSERVATION_DIM, ACTION_DIM, hidden_size=hidden_size, context_dim=context_dim
    )
    phi_v = ContextExtractor(
        OBSERVATION_DIM,
        ACTION_DIM,
        hidden_size=hidden_size,
        context_dim=context_dim,
        hidden_key=K.VALUE_HIDDEN,
        context_key=VALUE_CONTEXT,
    )
    width = OBSERVATION_DIM + context_dim
    actor = _actor([K.OBSERVATION, K.CONTEXT], width, num_cells)
    critic = _critic([K.OBSERVATION, VALUE_CONTEXT], width, num_cells)
    return TreasureAgent(actor, critic, [phi, phi_v])


def make_conservative_agent(*, num_cells: Sequence[int] = (64, 64)) -> TreasureAgent:
    """Plain MLP policy ``pi(a | o)`` and critic (no context)."""
    actor = _actor([K.OBSERVATION], OBSERVATION_DIM, num_cells)
    critic = _critic([K.OBSERVATION], OBSERVATION_DIM, num_cells)
    return TreasureAgent(actor, critic)


def make_ppo_loss(agent: TreasureAgent, cfg: PPOConfig) -> tuple[ClipPPOLoss, GAE]:
    """TorchRL's clipped PPO loss and GAE over the agent's (context-reading) actor and critic."""
    loss = ClipPPOLoss(
        agent.actor,
        agent.critic,
        clip_epsilon=cfg.clip_epsilon,
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    gae = GAE(gamma=cfg.gamma, lmbda=cfg.lmbda, value_network=agent.critic)
    return loss, gae


def collect(agent: TreasureAgent, env: EnvBase, horizon: int) -> TensorDictBase:
    """One batched episode per env, actions sampled; ``[num_envs, horizon]``, no grad."""
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        return env.rollout(horizon, agent.policy(), break_when_any_done=False)


def _ppo_update(
    agent: TreasureAgent, loss: ClipPPOLoss, optim: torch.optim.Optimizer, td, cfg: PPOConfig
) -> dict[str, torch.Tensor]:
    n = td.batch_size[0]
    for _ in range(cfg.epochs):
        for idx in torch.randperm(n).chunk(cfg.minibatches):
            batch = agent.annotate(td[idx])
            out = loss(batch)
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optim.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
            optim.step()
    return out.detach().select("loss_objective", "loss_critic", "entropy")


def train_ppo(
    agent: TreasureAgent,
    env: EnvBase,
    cfg: PPOConfig,
    *,
    callback: Callable[[int, dict[str, float]], None] | None = None,
) -> list[dict[str, float]]:
    """Trains ``agent`` on ``env`` (worlds drawn per episode); returns per-iteration metrics.

    ``return`` is the undiscounted training return before the penalty, ``up_rate`` the fraction of
    "up" actions; ``callback(iteration, metrics)`` is called after each iteration (logging).

    Examples:
        >>> from torchrl_maple.envs.treasure import TreasureExplorerEnv
        >>> agent = make_adaptable_agent(hidden_size=8, context_dim=4, num_cells=(8,))
        >>> cfg = PPOConfig(num_envs=16, iterations=2)
        >>> history = train_ppo(agent, TreasureExplorerEnv(16, seed=0), cfg)
        >>> sorted(history[-1])
        ['entropy', 'loss_critic', 'loss_objective', 'return', 'up_rate']
        >>> deploy = lambda w: agent.wrap_env(TreasureExplorerEnv(2, world=w))
        >>> res = evaluate(agent.policy(), deploy)
        >>> sorted(res["ghost"])
        ['cumulative', 'return', 'up']
    """
    env = agent.wrap_env(env)
    horizon = _horizon(env)
    loss, gae = make_ppo_loss(agent, cfg)
    optim = torch.optim.Adam(agent.parameters(), lr=cfg.lr)
    history = []
    for it in range(cfg.iterations):
        td = collect(agent, env, horizon)
        reward = td.get(K.NEXT_REWARD)
        up = td.get(K.ACTION)[..., UP : UP + 1].float()
        td.set(K.NEXT_REWARD, reward - cfg.unknown_penalty * up)
        with torch.no_grad():
            gae(agent.annotate(td))
        losses = _ppo_update(agent, loss, optim, td, cfg)
        metrics = {
            "return": reward.sum(1).mean().item(),
            "up_rate": up.mean().item(),
            **{k: v.item() for k, v in losses.items()},
        }
        history.append(metrics)
        if callback is not None:
            callback(it, metrics)
    return history


def evaluate(
    policy: TensorDictModule,
    make_env: Callable[[str], EnvBase],
    *,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
) -> dict[str, dict[str, list[float] | float]]:
    """Rolls ``policy`` out in each world; per world the mean return, the mean up-to-now cumulative
    reward at each step (Fig. 6) and the fraction of "up" at each step (Fig. 15).

    ``make_env(world)`` returns a (wrapped) batched env deploying that world; the episodes run
    through the package's one evaluation path (:func:`torchrl_maple.evaluation.evaluate`).
    """
    from torchrl_maple.evaluation import evaluate as evaluate_env

    results = {}
    for world in WORLDS:
        env = make_env(world)
        _horizon(env)
        out = evaluate_env(
            policy,
            env,
            max(1, env.batch_size.numel()),
            seed=None,
            deterministic=exploration == ExplorationType.DETERMINISTIC,
            keep_rollouts=True,
        )
        td = out["rollouts"][0]
        reward = td.get(K.NEXT_REWARD).squeeze(-1)  # [n, H]
        results[world] = {
            "return": out["return"],
            "cumulative": reward.cumsum(1).mean(0).tolist(),
            "up": td.get(K.ACTION)[..., UP].float().mean(0).tolist(),
        }
    return results


def _horizon(env: EnvBase) -> int:
    base = env.base_env if isinstance(env, TransformedEnv) else env
    if not hasattr(base, "horizon"):
        raise TypeError(
            f"expected a TreasureExplorerEnv (with a horizon), got {type(base).__name__}"
        )
    return int(base.horizon)
