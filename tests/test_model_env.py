"""The ensemble model env: penalty, termination, clipping, member choice, rollouts."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torch.nn import functional as F
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type

from torchrl_maple.data import DatasetStats, collect_dataset
from torchrl_maple.envs import (
    EnsembleModelEnv,
    get_termination,
    imagine,
    make_model_env,
    register_termination,
)
from torchrl_maple.envs.model_env import default_clip_bounds
from torchrl_maple.modules import ContextExtractor
from torchrl_maple.world_model import GaussianEnsemble

DO, DA, E = 3, 2, 4


def _stats(low=-1.0, high=1.0) -> DatasetStats:
    return DatasetStats(
        obs_mean=torch.zeros(DO),
        obs_std=torch.ones(DO),
        action_mean=torch.zeros(DA),
        action_std=torch.ones(DA),
        obs_min=torch.full((DO,), low),
        obs_max=torch.full((DO,), high),
        reward_min=-1.0,
        reward_max=1.0,
        n_transitions=10,
        n_trajectories=1,
        return_mean=0.0,
        return_min=0.0,
        return_max=0.0,
    )


def constant_model(delta=(1.0, 0.0, 0.0), logvars=(-60.0,) * E) -> GaussianEnsemble:
    """Member ``e`` predicts reward ``e``, ``s' - s = delta`` and log-variance ``logvars[e]``
    (before the soft bounds) whatever the input; ``min_logvar = -30`` allows a near-zero noise."""
    model = GaussianEnsemble(DO, DA, num_members=E, num_elites=2, hidden=8, layers=1)
    out = model.trunk.output_layer
    with torch.no_grad():
        out.weight.zero_()
        out.bias[:, 0, 0] = torch.arange(E, dtype=torch.float32)
        out.bias[:, 0, 1 : DO + 1] = torch.tensor(delta)
        out.bias[:, 0, DO + 1 :] = torch.tensor(logvars).unsqueeze(-1)
        model.min_logvar.fill_(-30.0)
    model.set_elites([1, 3])
    return model


def _start(n=6):
    return TensorDict({"observation": torch.zeros(n, DO), "prev_action": torch.zeros(n, DA)}, [n])


def _hand_penalty(model, members):
    raw = model.trunk.output_layer.bias[:, 0, DO + 1 :].detach()  # [E, 1 + do]
    lv = -30.0 + F.softplus(0.5 - F.softplus(0.5 - raw) + 30.0)  # the soft bounds, by hand
    return torch.sqrt(torch.exp(lv).sum(-1))[members].max()


def test_termination_rules_match_hand_made_states():
    hopper, walker, cheetah = (
        get_termination(n) for n in ("hopper", "Walker2d-v5", "halfcheetah-medium-v2")
    )
    ok_hopper = torch.tensor([1.2, 0.1] + [0.0] * 9)
    states = torch.stack(
        [
            ok_hopper,
            ok_hopper * torch.tensor([0.5] + [1.0] * 10),  # too low
            ok_hopper + torch.tensor([0.0, 0.15] + [0.0] * 9),  # tilted
            ok_hopper + torch.tensor([0.0] * 10 + [150.0]),  # |s| >= 100
            ok_hopper * float("nan"),
        ]
    )
    assert hopper(None, None, states).squeeze(-1).tolist() == [False, True, True, True, True]
    walk = torch.tensor([[1.2, 0.5], [0.7, 0.0], [2.1, 0.0], [1.0, -1.2], [1.0, 0.99]])
    walk = torch.cat([walk, torch.zeros(5, 15)], -1)
    assert walker(None, None, walk).squeeze(-1).tolist() == [False, True, True, True, False]
    run = torch.zeros(3, 17)
    run[1, 5], run[2, 0] = 99.9, -100.0
    assert cheetah(None, None, run).squeeze(-1).tolist() == [False, False, True]
    with pytest.raises(KeyError, match="register_termination"):
        get_termination("pong")
    register_termination("mytask", lambda o, a, s: s[:, :1] > 0, overwrite=True)
    assert get_termination("MyTask-v0")(None, None, torch.ones(1, 3)).item()


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_penalty_and_rewards_equal_hand_computation(precision):
    model = constant_model(logvars=(-1.0, 2.0, -3.0, 0.2))
    # bf16: the products in bfloat16 (8 bits of mantissa), the std and penalty in float32
    tol = {} if precision == "fp32" else {"rtol": 1e-2, "atol": 1e-2}
    for over, members in (("all", list(range(E))), ("elites", [1, 3])):
        for coef, clip in ((0.25, 40.0), (2.0, 0.5), (1.0, None)):
            env = EnsembleModelEnv(
                model,
                stats=_stats(),
                termination="none",
                penalty_coef=coef,
                penalty_clip=clip,
                penalty_over=over,
                precision=precision,
            )
            env.set_seed(7)
            td = env.reset(_start())
            td["action"] = torch.zeros(6, DA)
            nxt = env.step(td)["next"]
            u = _hand_penalty(model, members)
            u = u if clip is None else u.clamp(0, clip)
            torch.testing.assert_close(nxt["penalty"], u.expand(6, 1), **tol)
            # the sample: the chosen member's mean + its std * the env RNG's noise
            g = torch.Generator().manual_seed(7)
            torch.randint(2, (6,), generator=g)  # the member draw at reset
            noise = torch.randn(6, 1 + DO, generator=g)
            raw = model.trunk.output_layer.bias[:, 0, DO + 1 :].detach()
            lv = (-30.0 + F.softplus(0.5 - F.softplus(0.5 - raw) + 30.0))[td["model_index"]]
            reward = td["model_index"].float() + torch.exp(0.5 * lv[:, 0]) * noise[:, 0]
            torch.testing.assert_close(nxt["raw_reward"].squeeze(-1), reward, **tol)
            torch.testing.assert_close(nxt["reward"], nxt["raw_reward"] - coef * nxt["penalty"])
            torch.testing.assert_close(nxt["prev_action"], td["action"])


def test_reward_bounds_clip_only_the_penalized_reward():
    """``reward_bounds`` (the authors' per-step clip) clamps ``r - lambda * U``; the raw reward,
    the penalty, the next state and the RNG stream stay those of the unclipped env."""
    from torchrl_maple.objectives import penalized_reward_bounds

    model = constant_model(logvars=(-1.0, 2.0, -3.0, 0.2))
    outs = {}
    for bounds in (None, (-0.3, 0.4)):
        env = EnsembleModelEnv(
            model, stats=_stats(), termination="none", penalty_coef=0.25, reward_bounds=bounds
        )
        env.set_seed(7)
        td = env.reset(_start())
        td["action"] = torch.zeros(6, DA)
        outs[bounds] = env.step(td)["next"]
    free, clipped = outs[None], outs[(-0.3, 0.4)]
    for key in ("raw_reward", "penalty", "observation"):
        torch.testing.assert_close(clipped[key], free[key])
    torch.testing.assert_close(clipped["reward"], free["reward"].clamp(-0.3, 0.4))
    assert (clipped["reward"] != free["reward"]).any()
    with pytest.raises(ValueError, match="reward_bounds"):
        EnsembleModelEnv(model, stats=_stats(), termination="none", reward_bounds=(1.0, 0.0))
    # hand: rewards in [-2, 3], lambda 0.5, U <= 4 -> [-2 - 2, 3]
    r = torch.tensor([-2.0, 1.0, 3.0])
    assert penalized_reward_bounds(r, 0.5, 4.0) == (-4.0, 3.0)
    assert penalized_reward_bounds(r, 0.5, None) == (float("-inf"), 3.0)


def test_rollout_keeps_model_index_fixed_and_drawn_from_elites():
    env = EnsembleModelEnv(constant_model(), stats=_stats(), termination="none")
    env.set_seed(0)
    traj = imagine(env, _start(200), None, horizon=5)
    idx = traj["model_index"]
    assert (idx == idx[:, :1]).all()
    assert set(idx.unique().tolist()) == {1, 3}
    torch.testing.assert_close(
        traj["next", "raw_reward"].squeeze(-1), idx.float(), atol=1e-4, rtol=0
    )
    step_env = EnsembleModelEnv(
        constant_model(), stats=_stats(), termination="none", member_choice="step"
    )
    traj = imagine(step_env, _start(200), None, horizon=5)
    used = traj["next", "model_index"]
    assert (used != used[:, :1]).any() and set(used.unique().tolist()) == {1, 3}
    torch.testing.assert_close(
        traj["next", "raw_reward"].squeeze(-1), used.float(), atol=1e-4, rtol=0
    )


def test_rollout_stops_at_termination_with_valid_mask():
    # s0 on dim 0, +1 per step; terminate once s'[0] >= 2.9: the first done is step t_k
    env = EnsembleModelEnv(
        constant_model(), stats=_stats(), termination=lambda o, a, s: s[:, :1] >= 2.9
    )
    start = _start(4)
    start["observation"][:, 0] = torch.tensor([0.0, 0.5, 1.0, 2.5])
    traj = imagine(env, start, None, horizon=5)
    first_done = [2, 2, 1, 0]  # s' = s0 + t + 1 >= 2.9
    for row, t_done in enumerate(first_done):
        assert traj["next", "terminated"][row, t_done].item()
        assert not traj["next", "terminated"][row, :t_done].any()
        assert traj["valid"][row].tolist() == [t <= t_done for t in range(5)]
    # finished rows keep stepping (no reset): the state keeps moving
    assert (traj["next", "observation"][:, -1, 0] > traj["observation"][:, -1, 0]).all()


def test_rollout_respects_clip_bounds():
    stats = _stats()
    low, high = default_clip_bounds(stats)
    assert low.tolist() == [-100.0] * DO and high.tolist() == [100.0] * DO
    wide = _stats(-300.0, 200.0)  # data range 500 -> bounds widened by 5%
    assert default_clip_bounds(wide)[0].tolist() == [-325.0] * DO
    assert default_clip_bounds(wide)[1].tolist() == [225.0] * DO
    env = EnsembleModelEnv(
        constant_model(delta=(1.0, -1.0, 0.0)),
        stats=stats,
        termination="none",
        clip_bounds=(-1.5, 2.5),
    )
    traj = imagine(env, _start(3), None, horizon=4)
    nxt = traj["next", "observation"]
    assert nxt.max() <= 2.5 and nxt.min() >= -1.5
    # dim 1 goes -1 -> -2 (clipped to -1.5): the second step leaves the bounds and terminates
    assert traj["next", "terminated"][:, :, 0].tolist() == [[False, True, True, True]] * 3
    assert traj["valid"].tolist() == [[True, True, False, False]] * 3
    torch.testing.assert_close(nxt[0, 1], torch.tensor([2.0, -1.5, 0.0]), atol=1e-3, rtol=0)


def _gru_policy(hidden=8):
    ctx = ContextExtractor(DO, DA, hidden_size=hidden, context_dim=2)
    cat = TensorDictModule(
        lambda o, z: torch.cat([o, z], -1), in_keys=["observation", "context"], out_keys=["_x"]
    )
    head = TensorDictModule(
        nn.Sequential(nn.Linear(DO + 2, DA), nn.Tanh()), in_keys=["_x"], out_keys=["action"]
    )
    return TensorDictSequential(ctx, cat, head)


def test_recurrent_policy_state_and_extra_keys_are_carried():
    torch.manual_seed(0)
    env = EnsembleModelEnv(constant_model(), stats=_stats(), termination="none")
    start = _start(5)
    start["policy_hidden"] = torch.randn(5, 1, 8)
    start["value_hidden"] = torch.randn(5, 1, 3)
    start["is_init"] = torch.zeros(5, 1, dtype=torch.bool)
    start["prev_action"] = torch.rand(5, DA)
    before = start.clone()
    traj = imagine(env, start, _gru_policy(), horizon=4)
    assert set(start.keys()) == set(before.keys()) and (start == before).all()  # input untouched
    torch.testing.assert_close(traj["policy_hidden"][:, 0], start["policy_hidden"])
    torch.testing.assert_close(traj["policy_hidden"][:, 1:], traj["next", "policy_hidden"][:, :-1])
    assert not torch.allclose(traj["policy_hidden"][:, 1], traj["policy_hidden"][:, 0])
    torch.testing.assert_close(
        traj["value_hidden"], start["value_hidden"].unsqueeze(1).expand(5, 4, 1, 3)
    )
    torch.testing.assert_close(traj["prev_action"][:, 0], start["prev_action"])
    torch.testing.assert_close(traj["prev_action"][:, 1:], traj["action"][:, :-1])
    assert not traj["is_init"].any()
    # the per-step penalty is an observation-spec key: zero at reset, then carried by step_mdp
    assert traj["next", "penalty"].shape == (5, 4, 1) and (traj["penalty"][:, 0] == 0).all()
    torch.testing.assert_close(traj["penalty"][:, 1:], traj["next", "penalty"][:, :-1])


@pytest.mark.parametrize("n", [1, 20000])
def test_one_to_many_start_states(n):
    env = EnsembleModelEnv(constant_model(), stats=_stats(), termination="none")
    traj = imagine(env, _start(n), None, horizon=2)
    assert traj.shape == (n, 2) and traj["valid"].all()
    assert torch.allclose(traj["next", "observation"][:, -1, 0], torch.full((n,), 2.0), atol=1e-3)


def test_bad_inputs_fail_clearly():
    model = constant_model()
    env = EnsembleModelEnv(model, stats=_stats(), termination="none")
    with pytest.raises(ValueError, match="'observation'"):
        env.reset(TensorDict({"x": torch.zeros(2, 1)}, [2]))
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        env.reset(TensorDict({"observation": torch.zeros(2, 4)}, [2]))
    with pytest.raises(ValueError, match="penalty_over"):
        EnsembleModelEnv(model, stats=_stats(), penalty_over="max")
    with pytest.raises(ValueError, match="member_choice"):
        EnsembleModelEnv(model, stats=_stats(), member_choice="episode")
    bad = _stats()
    bad.obs_mean = torch.zeros(5)
    with pytest.raises(ValueError, match="dims"):
        EnsembleModelEnv(model, stats=bad)


def test_soft_bound_hand_formula_is_the_one_used():
    model = constant_model()
    lv = torch.tensor([-1.0])
    hand = -30.0 + F.softplus((0.5 - F.softplus(0.5 - lv)) + 30.0)
    torch.testing.assert_close(
        model.bound_logvar(lv.view(1, 1, 1).expand(1, 1, DO + 1))[0, 0, 0], hand[0]
    )


def _pool(m=50, hid=8):
    """Start states whose stored recurrent state encodes the row: ``h[i] = obs[i, 0]``."""
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(m, DO, generator=g)
    prev = torch.rand(m, DA, generator=g)
    hidden = obs[:, :1].unsqueeze(-1).expand(m, 1, hid).clone()
    return TensorDict({"observation": obs, "prev_action": prev, "policy_hidden": hidden}, [m])


def _batched_env(n=7, hid=8, **kw):
    states = {"policy_hidden": (1, hid), "value_hidden": (1, 3)}
    return EnsembleModelEnv(
        constant_model(),
        stats=_stats(-5.0, 5.0),
        termination="none",
        start_states=_pool(hid=hid),
        batch_size=n,
        recurrent_states=states,
        **kw,
    )


@pytest.mark.parametrize("member_choice", ["trajectory", "step"])
def test_specs_pass_and_reset_alone_draws_stored_starts(member_choice):
    env = _batched_env(member_choice=member_choice)
    check_env_specs(env)
    env.set_seed(3)
    td = env.reset()
    assert td.batch_size == (7,) and not td["is_init"].any()
    pool = env.start_states
    rows = [int((pool["observation"] == o).all(-1).nonzero()) for o in td["observation"]]
    torch.testing.assert_close(td["prev_action"], pool["prev_action"][rows])
    torch.testing.assert_close(td["policy_hidden"], pool["policy_hidden"][rows])
    assert (td["value_hidden"] == 0).all()  # declared, not set yet: zero
    env.set_start_states("value_hidden", torch.ones(50, 1, 3))
    assert (env.reset()["value_hidden"] == 1).all()
    with pytest.raises(ValueError, match=r"\(50, 1, 3\)"):
        env.set_start_states("value_hidden", torch.ones(50, 3))
    with pytest.raises(KeyError, match="recurrent"):
        env.set_start_states("other_hidden", torch.ones(50, 1, 3))


def test_set_seed_fixes_starts_members_and_noise():
    def run(seed):
        env = _batched_env(n=20)
        env.set_seed(seed)
        return imagine(env, None, None, horizon=3)

    a, b, c = run(1), run(1), run(2)
    for key in ["observation", "model_index", ("next", "raw_reward")]:
        torch.testing.assert_close(a[key], b[key])
    assert not torch.equal(a["observation"][:, 0], c["observation"][:, 0])


def test_collector_keeps_the_stored_recurrent_start_states():
    env = _batched_env(n=30, hid=8)
    env.set_seed(0)
    policy = _gru_policy(hidden=8)
    collector = Collector(
        env, policy, frames_per_batch=30 * 4, total_frames=240, reset_at_each_iter=True
    )
    with set_exploration_type(ExplorationType.RANDOM):
        batches = list(collector)
    collector.shutdown()
    for batch in batches:
        assert batch.shape == (30, 4)
        # the first step's state is the stored one (h = obs[:, 0]), never zeroed by a primer
        first = batch["policy_hidden"][:, 0]
        torch.testing.assert_close(first, batch["observation"][:, 0, :1, None].expand(30, 1, 8))
        assert first.abs().sum() > 0 and not batch["is_init"].any()
        # then the policy's GRU carries it; the critics' state is carried unchanged
        torch.testing.assert_close(
            batch["policy_hidden"][:, 1:], batch["next", "policy_hidden"][:, :-1]
        )
        assert (batch["value_hidden"] == 0).all()
    assert not torch.equal(batches[0]["observation"][:, 0], batches[1]["observation"][:, 0])


def test_make_model_env_from_a_model_or_a_saved_file(tmp_path):
    from torchrl_maple.world_model.file_format import save_world_model

    ds = collect_dataset("Pendulum-v1", 300, seed=0, progress=False)
    model = GaussianEnsemble(3, 1, num_members=3, num_elites=2, hidden=8, layers=1, stats=ds.stats)
    path = save_world_model(tmp_path / "wm.pt", model, ds)
    for source in (model, path):
        env = make_model_env(source, ds, batch_size=6, termination="none", penalty_coef=0.5)
        check_env_specs(env)
        assert env.batch_size == (6,) and env.penalty_coef == 0.5
        assert env.action_spec.space.high.max().item() == 2.0  # Pendulum's bounds
    with pytest.raises(TypeError, match="OfflineDataset"):
        make_model_env(model, ds.data, batch_size=6)
    with pytest.raises(ValueError, match="batch_size"):
        make_model_env(model, ds, batch_size=0, termination="none")
    ds.metadata.pop("env_id", None)
    with pytest.raises(ValueError, match="termination="):
        make_model_env(model, ds, batch_size=6)
    with pytest.raises(ValueError, match="start_states"):
        EnsembleModelEnv(model, stats=ds.stats, termination="none").reset()


def test_the_env_id_given_to_read_d4rl_is_the_datasets_env_downstream(tmp_path):
    """A file whose metadata names no env: the env_id a user gives read_d4rl is the one the
    model env (termination, action bounds) uses, D4RL names resolved to their v5 env."""
    import h5py

    from torchrl_maple.data import read_d4rl, write_d4rl

    ds = collect_dataset("Pendulum-v1", 300, seed=0, progress=False)
    path = write_d4rl(tmp_path / "p.hdf5", ds.data, {"quality": "random"})
    with h5py.File(path, "a") as f:  # a file that names no env at all
        for group in (f, f.get("metadata")):
            if group is not None and "env_id" in group.attrs:
                del group.attrs["env_id"]
        if "metadata/env_id" in f:
            del f["metadata/env_id"]
    assert read_d4rl(path).env_id is None
    given = read_d4rl(path, env_id="Pendulum-v1")
    assert given.env_id == "Pendulum-v1"
    model = GaussianEnsemble(3, 1, num_members=3, num_elites=2, hidden=8, layers=1, stats=ds.stats)
    env = make_model_env(model, given, batch_size=8)  # no termination= needed
    check_env_specs(env)
    assert env.action_spec.space.high.max().item() == 2.0  # Pendulum's bounds, not (-1, 1)
