"""The baselines as their references run them: per-task settings chosen by ``task=``, the
references' actors (shapes and log-likelihoods against hand computations), the reward
normalisation (TD3+BC's update: ``test_td3bc_update_order.py``)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from tiny_parts import random_transitions

from torchrl_maple import keys as K
from torchrl_maple.baselines import make_baseline
from torchrl_maple.baselines.networks import make_cql_actor, make_iql_actor
from torchrl_maple.baselines.rewards import reward_scale
from torchrl_maple.errors import DatasetError

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "recipes" / "config")
TASKS = [
    f"{env}-{q}"
    for env in ("halfcheetah", "hopper", "walker2d")
    for q in ("random", "medium", "medium-replay", "medium-expert", "expert")
]


def _hparams(*overrides: str) -> dict:
    with initialize_config_dir(CONFIG_DIR, version_base=None):
        cfg = compose("offline", overrides=list(overrides))
    return OmegaConf.to_container(cfg.algo.hparams, resolve=True)


def test_task_picks_the_published_values():
    hopper = _hparams("algo=iql", "task=hopper-medium")
    walker = _hparams("algo=iql", "task=walker2d-medium")
    # CORL configs/offline/iql/hopper/medium_v2.yaml: deterministic actor, tau 0.001
    assert hopper["deterministic_actor"] is True and hopper["tau"] == 0.001
    assert walker["deterministic_actor"] is False and walker["tau"] == 0.005
    assert hopper["normalize_reward"] and walker["normalize_reward"]  # the IQL paper
    assert _hparams("algo=cql", "task=hopper-medium")["normalize_reward"] is True
    assert _hparams("algo=cql", "task=walker2d-medium")["normalize_reward"] is False
    # a command-line override wins over the task file
    assert _hparams("algo=iql", "task=hopper-medium", "algo.hparams.tau=0.01")["tau"] == 0.01
    # no task: the algo file's defaults
    assert _hparams("algo=iql")["deterministic_actor"] is False


@pytest.mark.parametrize("algo", ["iql", "cql", "td3bc", "bc"])
def test_every_task_has_a_file_that_builds(algo):
    for task in TASKS:
        assert (Path(CONFIG_DIR) / "baseline" / algo / f"{task}.yaml").is_file(), (algo, task)
    hp = _hparams(f"algo={algo}", "task=hopper-medium-expert")
    make_baseline(algo, 3, 2, hparams=hp)  # every key is a known hyper-parameter


def test_iql_actor_is_a_gaussian_around_a_tanh_mean():
    torch.manual_seed(0)
    actor = make_iql_actor(3, 2, hidden=[8], action_low=-2.0, action_high=2.0)
    head = actor.module[0].module[1]
    with torch.no_grad():
        head.log_std.copy_(torch.tensor([-0.5, 30.0]))  # the second is clamped to 2
    obs, act = torch.randn(5, 3), torch.rand(5, 2) * 2 - 1
    td = TensorDict({K.OBSERVATION: obs}, [5])
    dist = actor.get_dist(td)
    mlp_out = actor.module[0].module[0](obs)
    mean = 2.0 * torch.tanh(mlp_out)
    std = torch.tensor([math.exp(-0.5), math.exp(2.0)])
    hand = -((act - mean) ** 2) / (2 * std**2) - torch.log(std) - 0.5 * math.log(2 * math.pi)
    assert dist.log_prob(act).shape == (5,)
    torch.testing.assert_close(dist.log_prob(act), hand.sum(-1))
    torch.testing.assert_close(actor(td.clone())[K.ACTION], mean)  # deployed: the mean
    assert actor(TensorDict({K.OBSERVATION: torch.randn(4, 7, 3)}, [4, 7]))[K.ACTION].shape == (
        4,
        7,
        2,
    )
    # the scale does not depend on the state
    assert torch.equal(dist.base_dist.scale[0], dist.base_dist.scale[4])


def test_deterministic_iql_has_the_gradient_of_the_weighted_mse():
    """CORL's DeterministicPolicy loss ``mean(w |pi(s) - a|^2)``: the same gradient."""
    torch.manual_seed(1)
    actor = make_iql_actor(3, 2, hidden=[8], deterministic=True)
    obs, act, w = torch.randn(6, 3), torch.rand(6, 2) * 2 - 1, torch.rand(6)
    td = TensorDict({K.OBSERVATION: obs}, [6])
    params = [p for p in actor.parameters() if p.requires_grad]
    assert len(params) == 4  # two linear layers; the scale is a fixed buffer
    g1 = torch.autograd.grad(-(w * actor.get_dist(td).log_prob(act)).mean(), params)
    pred = actor(td.clone())[K.ACTION]
    g2 = torch.autograd.grad((w * ((pred - act) ** 2).sum(-1)).mean(), params)
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b)


def test_cql_actor_is_corls_tanh_gaussian():
    torch.manual_seed(2)
    actor = make_cql_actor(3, 2, hidden=[8, 8])
    obs = torch.randn(4, 3)
    mlp = actor.module[0].module[0].mlp
    last = [m for m in mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
    assert torch.all(last.bias == 0) and last.weight.abs().max() < 0.05  # gain 1e-2
    out = actor.module[0].module[0](obs)
    loc, log_std = out.chunk(2, -1)
    dist = actor.get_dist(TensorDict({K.OBSERVATION: obs}, [4]))
    torch.testing.assert_close(dist.scale, (log_std - 1.0).clamp(-20, 2).exp())  # offset -1
    action = actor(TensorDict({K.OBSERVATION: obs}, [4]))[K.ACTION]
    torch.testing.assert_close(action, torch.tanh(loc))


def _episodes(returns_per_episode, done_last=True):
    rewards, episode, done = [], [], []
    for i, (ret, n) in enumerate(returns_per_episode):
        rewards += [ret / n] * n
        episode += [i] * n
        done += [False] * (n - 1) + [True]
    if not done_last:
        done[-1] = False
    n = len(rewards)
    return TensorDict(
        {
            K.EPISODE: torch.tensor(episode),
            "next": {
                "reward": torch.tensor(rewards).unsqueeze(-1),
                "done": torch.tensor(done).unsqueeze(-1),
            },
        },
        [n],
    )


def test_reward_scale_is_1000_over_the_return_range():
    # returns 10, 40, 25 and an unfinished tail of 1000: range 30 -> 1000 / 30
    data = _episodes([(10.0, 4), (40.0, 5), (25.0, 2), (1000.0, 3)], done_last=False)
    assert reward_scale(data) == pytest.approx(1000.0 / 30.0)
    with pytest.raises(DatasetError, match="normalize_reward=false"):
        reward_scale(_episodes([(10.0, 4)]))


def test_td3bc_q1_actor_loss_equals_torchrls():
    lean = make_baseline("td3bc", 3, 2, hparams={"hidden": [16]}, seed=0)
    full = make_baseline("td3bc", 3, 2, hparams={"hidden": [16]}, seed=0, lean=False)
    assert type(lean.loss).__name__ == "TD3BCQ1Loss" and type(full.loss).__name__ == "TD3BCLoss"
    td = TensorDict({K.OBSERVATION: torch.randn(8, 3), K.ACTION: torch.rand(8, 2) * 2 - 1}, [8])
    (la, ma), (lf, mf) = lean.loss.actor_loss(td.clone()), full.loss.actor_loss(td.clone())
    torch.testing.assert_close(la, lf)
    for key in ("bc_loss", "lmbd", "state_action_value_actor"):
        torch.testing.assert_close(ma[key], mf[key])
    ga = torch.autograd.grad(la, lean.groups["actor"].params)
    gf = torch.autograd.grad(lf, full.groups["actor"].params)
    for a, b in zip(ga, gf):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize("deterministic", [False, True])
def test_iql_shared_pass_equals_torchrls_loss(deterministic):
    hp = {"hidden": [16], "deterministic_actor": deterministic}
    lean = make_baseline("iql", 3, 2, hparams=hp, seed=0)
    full = make_baseline("iql", 3, 2, hparams=hp, seed=0, lean=False)
    assert type(lean.loss).__name__ == "IQLSharedLoss"
    td = random_transitions(8, 3, 2, torch.Generator().manual_seed(0), max_action=0.9)
    out_l, out_f = lean.loss(td.clone()), full.loss(td.clone())
    for key in ("loss_actor", "loss_qvalue", "loss_value", "entropy"):
        torch.testing.assert_close(out_l[key], out_f[key])
    for name, group in lean.groups.items():
        term = group.terms[0]
        gl = torch.autograd.grad(out_l[term], group.params, retain_graph=True)
        gf = torch.autograd.grad(out_f[term], full.groups[name].params, retain_graph=True)
        for a, b in zip(gl, gf):
            torch.testing.assert_close(a, b)
