"""IQL, CQL, TD3+BC and BC on TorchRL's losses: parameter isolation, learning, config sync."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_maple.baselines import (
    BASELINES,
    DEFAULTS,
    BaselineTrainer,
    OfflineConfig,
    make_baseline,
)
from torchrl_maple.errors import ConfigError

SMALL = {
    "iql": {"hidden": [32, 32]},
    "cql": {"hidden": [32, 32], "actor_hidden": [32, 32], "num_random": 4, "actor_lr": 3e-4},
    "td3bc": {"hidden": [32, 32]},
    "bc": {"hidden": [32, 32]},
}
ENV, GAINS, NOISE = "InvertedPendulum-v5", np.array([1.0, 20.0, 2.0, 2.0]), 2.0


def _batch(n=64, obs_dim=4, act_dim=1, seed=0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "observation": torch.randn(n, obs_dim, generator=g),
            "action": torch.rand(n, act_dim, generator=g) * 6 - 3,
            ("next", "observation"): torch.randn(n, obs_dim, generator=g),
            ("next", "reward"): torch.randn(n, 1, generator=g),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        },
        [n],
    )


def _terms(baseline, batch, group) -> torch.Tensor:
    out = baseline.loss(batch.clone())
    return sum(out[t] for t in baseline.groups[group].terms)


@pytest.mark.parametrize("name", BASELINES)
def test_each_loss_moves_only_its_own_parameters(name):
    torch.manual_seed(0)
    b = make_baseline(name, 4, 1, action_bounds=(-3.0, 3.0), hparams=SMALL[name])
    batch = _batch()
    for group, spec in b.groups.items():
        for g in b.groups.values():
            for p in g.params:
                p.grad = None
        _terms(b, batch, group).backward()
        own = [p.grad for p in spec.params]
        assert all(g is not None for g in own) and any(g.abs().sum() > 0 for g in own), group
        for other, ospec in b.groups.items():
            if other != group:
                assert all(p.grad is None or not p.grad.any() for p in ospec.params), (
                    f"{name}: the {group} terms moved the {other} parameters"
                )


@pytest.mark.parametrize("name", BASELINES)
def test_each_group_loss_falls_on_a_fixed_batch(name):
    torch.manual_seed(0)
    b = make_baseline(name, 4, 1, action_bounds=(-3.0, 3.0), hparams=SMALL[name])
    batch = _batch()
    for group, spec in b.groups.items():
        opt = torch.optim.Adam(spec.params, lr=1e-3)
        before = _terms(b, batch, group).item()
        for _ in range(60):
            opt.zero_grad()
            _terms(b, batch, group).backward()
            opt.step()
        after = _terms(b, batch, group).item()
        assert after < before, f"{name}/{group}: {before:.4f} -> {after:.4f}"


@pytest.mark.parametrize("name", BASELINES)
def test_every_network_is_a_relu_mlp_as_in_corl(name):
    """CORL's actors and critics are ReLU MLPs; TorchRL's ``MLP`` defaults to Tanh."""
    b = make_baseline(name, 4, 1, action_bounds=(-3.0, 3.0))
    nets = [b.loss.actor_network]
    for attr in ("qvalue_network", "value_network"):
        if hasattr(b.loss, attr):
            nets.append(getattr(b.loss, attr))
    for net in nets:
        kinds = {type(m) for m in net.modules()}
        assert nn.ReLU in kinds and nn.Tanh not in kinds, (
            f"{name}: {sorted(k.__name__ for k in kinds)}"
        )
        relus = sum(isinstance(m, nn.ReLU) for m in net.modules())
        hidden = DEFAULTS[name].get("actor_hidden" if net is nets[0] else "hidden")
        assert relus == len(hidden or DEFAULTS[name]["hidden"]), (name, relus)


def test_config_files_state_the_library_defaults():
    from omegaconf import OmegaConf

    for name in BASELINES:
        cfg = OmegaConf.load(f"recipes/config/algo/{name}.yaml")
        assert cfg.name == name and cfg.kind == "offline"
        assert OmegaConf.to_container(cfg.hparams) == DEFAULTS[name], name


def test_unknown_baseline_and_hyper_parameter_raise():
    with pytest.raises(ValueError, match="unknown baseline"):
        make_baseline("awac", 4, 1)
    with pytest.raises(ValueError, match="expectile"):
        make_baseline("td3bc", 4, 1, hparams={"expectile": 0.9})


@pytest.mark.parametrize(
    "name, kwargs, key",
    [
        ("iql", {"hparams": {"expectile": 1.5}}, "hparams.expectile"),
        ("iql", {"hparams": {"hidden": []}}, "hparams.hidden"),
        ("cql", {"hparams": {"num_random": 0}}, "hparams.num_random"),
        ("td3bc", {"hparams": {"policy_freq": 0}}, "hparams.policy_freq"),
        ("td3bc", {"hparams": {"alpha": float("nan")}}, "hparams.alpha"),
        ("bc", {"hparams": {"actor_lr": -1e-3}}, "hparams.actor_lr"),
        ("iql", {"hparams": {"temperature": "3"}}, "hparams.temperature"),
        ("iql", {"hparams": [("tau", 0.1)]}, "hparams"),
        ("bc", {"action_bounds": (1.0, -1.0)}, "action_bounds"),
        ("bc", {"action_bounds": (float("-inf"), 1.0)}, "action_bounds"),
        ("bc", {"action_bounds": None}, "action_bounds"),
    ],
)
def test_bad_settings_raise_the_package_error_naming_them(name, kwargs, key):
    """``make_baseline`` checks its hyper-parameters (as the recipe does) and its sizes before
    any network is built: the package's error, naming the entry."""
    with pytest.raises(ConfigError) as err:
        make_baseline(name, 4, 1, **kwargs)
    assert str(err.value).startswith(f"{key}=")


@pytest.mark.parametrize("dims", [(0, 1), (4, -1), (4.5, 1), (True, 1)])
def test_bad_dimensions_raise(dims):
    with pytest.raises(ConfigError, match="_dim="):
        make_baseline("bc", *dims)


@pytest.fixture(scope="module")
def pendulum_medium():
    """A 'medium' InvertedPendulum-v5 dataset: a balancing linear controller with heavy noise
    (it falls after ~85 steps on average; the noiseless controller balances for 1000)."""
    from torchrl_maple.data import collect_dataset

    rng = np.random.default_rng(0)

    def policy(obs):
        return GAINS @ obs + NOISE * rng.standard_normal(1)

    return collect_dataset(ENV, 5000, seed=0, policy=policy, progress=False)


def _train(name, dataset, updates):
    torch.manual_seed(0)
    stats = dataset.stats
    b = make_baseline(
        name,
        4,
        1,
        action_bounds=(-3.0, 3.0),
        obs_mean=stats.obs_mean,
        obs_std=stats.obs_std,
        hparams=SMALL[name],
    )
    cfg = OfflineConfig(updates=updates, batch_size=128, eval_every=updates, eval_episodes=5)
    return BaselineTrainer(dataset, b, cfg, ENV, progress=False).train()


def _random_return() -> float:
    from torchrl_maple.data import collect_dataset

    return collect_dataset(ENV, 500, seed=1, progress=False).stats.return_mean


def test_bc_reaches_80_percent_of_the_behaviour_return(pendulum_medium):
    behaviour = pendulum_medium.stats.return_mean
    assert 40 < behaviour < 200  # a medium dataset: the data policy often falls
    summary = _train("bc", pendulum_medium, 300)
    assert summary["last_return"] >= 0.8 * behaviour


@pytest.mark.parametrize(("name", "updates"), [("iql", 1000), ("td3bc", 500), ("cql", 300)])
def test_offline_rl_beats_the_random_policy(pendulum_medium, name, updates):
    random_return = _random_return()
    summary = _train(name, pendulum_medium, updates)
    assert summary["last_return"] > max(3 * random_return, random_return + 20)


def test_resume_continues_where_the_killed_run_stopped(pendulum_medium, tmp_path):
    def trainer(updates, resume, ckpt_dir):
        torch.manual_seed(0)
        b = make_baseline("bc", 4, 1, action_bounds=(-3.0, 3.0), hparams=SMALL["bc"])
        cfg = OfflineConfig(
            updates=updates, batch_size=32, eval_every=20, eval_episodes=1, eval_max_steps=20
        )
        return BaselineTrainer(
            pendulum_medium, b, cfg, ENV, progress=False, resume=resume, checkpoint_dir=ckpt_dir
        )

    reference = trainer(60, False, tmp_path / "ref")
    ref_summary = reference.train()
    killed = trainer(40, False, tmp_path / "run").train()  # "killed" after its checkpoint at 40
    resumed = trainer(60, True, tmp_path / "run")
    summary = resumed.train()
    assert summary["updates"] == 60
    # the run's training time sums its processes: the checkpoint carries the first one's
    first = killed["seconds"]
    assert sum(v for k, v in first.items() if k != "training") <= resumed.resumed_seconds
    assert resumed.resumed_seconds <= first["training"] < summary["seconds"]["training"]
    assert [p["updates"] for p in summary["curve"]] == [20, 40, 60]
    ref_w = reference.baseline.loss.actor_network_params.flatten_keys().values()
    new_w = resumed.baseline.loss.actor_network_params.flatten_keys().values()
    assert all(torch.equal(a, b) for a, b in zip(ref_w, new_w))
    assert summary["curve"] == ref_summary["curve"]


def test_a_checkpoint_of_another_algo_is_refused(pendulum_medium, tmp_path):
    from torchrl_maple.checkpoint import CheckpointError

    cfg = OfflineConfig(updates=10, batch_size=16, eval_every=10, eval_episodes=1, eval_max_steps=5)
    bc = make_baseline("bc", 4, 1, action_bounds=(-3.0, 3.0), hparams=SMALL["bc"])
    BaselineTrainer(pendulum_medium, bc, cfg, ENV, progress=False, checkpoint_dir=tmp_path).train()
    td3 = make_baseline("td3bc", 4, 1, action_bounds=(-3.0, 3.0), hparams=SMALL["td3bc"])
    trainer = BaselineTrainer(
        pendulum_medium, td3, cfg, ENV, progress=False, resume=True, checkpoint_dir=tmp_path
    )
    with pytest.raises(CheckpointError, match="td3bc"):
        trainer.train()


def test_td3bc_steps_its_actor_and_targets_every_second_update(pendulum_medium):
    cfg = OfflineConfig(updates=3, batch_size=16, eval_every=3, eval_episodes=1, eval_max_steps=5)
    b = make_baseline("td3bc", 4, 1, action_bounds=(-3.0, 3.0), hparams=SMALL["td3bc"])
    trainer = BaselineTrainer(pendulum_medium, b, cfg, ENV, progress=False)
    actor = b.groups["actor"].params[0]
    snapshots = [actor.detach().clone()]
    trainer.register_op("post_optim", lambda: snapshots.append(actor.detach().clone()))
    trainer.train()
    moved = [not torch.equal(a, b) for a, b in zip(snapshots, snapshots[1:])]
    assert moved == [False, True, False] and trainer.updates == 3


def test_td3bc_nan_stops_training_like_the_one_step_baselines(pendulum_medium):
    """The sequential update computes its losses outside ``compute_loss``; the trainer's
    NaN/inf check still sees them."""
    from torchrl_maple.errors import NonFiniteError

    cfg = OfflineConfig(updates=6, batch_size=16, eval_every=6, eval_episodes=1, eval_max_steps=5)
    b = make_baseline("td3bc", 4, 1, action_bounds=(-3.0, 3.0), hparams=SMALL["td3bc"])
    for group in b.groups.values():
        group.lr = 1e30  # the first critic step throws the weights to inf
    trainer = BaselineTrainer(pendulum_medium, b, cfg, ENV, progress=False)
    with pytest.raises(NonFiniteError, match=r"loss_\w+ became NaN or inf at update \d+"):
        trainer.train()


def test_iql_actor_lr_follows_a_cosine_over_the_run(pendulum_medium):
    cfg = OfflineConfig(updates=4, batch_size=16, eval_every=4, eval_episodes=1, eval_max_steps=5)
    b = make_baseline("iql", 4, 1, action_bounds=(-3.0, 3.0), hparams=SMALL["iql"])
    trainer = BaselineTrainer(pendulum_medium, b, cfg, ENV, progress=False)
    trainer.train()
    lrs = [g["lr"] for g in trainer.optimizer.param_groups]  # actor, qvalue, value
    assert lrs[0] == pytest.approx(0.0, abs=1e-12) and lrs[1] == lrs[2] == 3e-4


@pytest.mark.parametrize(
    "change, match",
    [
        ({"obs_dim": 5}, r"\[observations\]: dimension 4 does not fit the bc networks"),
        ({"action_dim": 2}, r"\[actions\]: dimension 1 does not fit the bc networks"),
        ({"env": "Hopper-v5"}, r"\[observations\]: dimension 4 does not match env"),
        ({"env": "NoSuchEnv-v0"}, r"^env_id='NoSuchEnv-v0'"),
        ({"config": {"updates": 10}}, r"^config='dict': must be of type OfflineConfig"),
    ],
)
def test_trainer_refuses_inputs_that_do_not_fit(pendulum_medium, change, match):
    """A baseline built for other sizes, an env the data was not collected in, or a config of
    the wrong type: the package's error, before any update."""
    from torchrl_maple.errors import MapleError

    b = make_baseline(
        "bc",
        change.get("obs_dim", 4),
        change.get("action_dim", 1),
        action_bounds=(-3.0, 3.0),
        hparams=SMALL["bc"],
    )
    cfg = change.get("config", OfflineConfig(updates=10, eval_every=10, eval_episodes=1))
    with pytest.raises(MapleError, match=match):
        BaselineTrainer(pendulum_medium, b, cfg, change.get("env", ENV), progress=False)
