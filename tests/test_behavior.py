"""Behaviour policies (SAC online) and the datasets collected from their snapshots."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type

from torchrl_maple import keys as K
from torchrl_maple.behavior import SACConfig, SACTrainer, SnapshotPolicy, make_actor, save_snapshot
from torchrl_maple.behavior.agent import make_actor_net
from torchrl_maple.behavior.datasets import QUALITIES, collect_quality, concat_datasets
from torchrl_maple.behavior.manifest import (
    MAX_SNAPSHOT_BYTES,
    MEDIUM_TARGETS,
    SNAPSHOT_DIR,
    check_manifest,
    load_manifest,
    publish_run,
    select_snapshots,
    snapshot_file,
)
from torchrl_maple.behavior.report import main as report_main
from torchrl_maple.behavior.report import plot_learning_curves
from torchrl_maple.data import collect_dataset, env_dims, read_d4rl
from torchrl_maple.io import load_torch_file

PENDULUM = SACConfig(
    total_steps=4000,
    init_random_steps=500,
    batch_size=128,
    hidden=(64, 64),
    lr=1e-3,
    eval_every=500,
    checkpoint_every=500,
    eval_episodes=3,
    seed=0,
)


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    """A tiny SAC run on Pendulum-v1, interrupted at 2000 steps and resumed to 4000."""
    torch.set_num_threads(1)
    run_dir = tmp_path_factory.mktemp("pendulum_run")
    first = SACTrainer("Pendulum-v1", PENDULUM, run_dir, progress=False).train(stop_at=2000)
    resumed = SACTrainer("Pendulum-v1", PENDULUM, run_dir, progress=False)
    saved = load_torch_file(run_dir / "checkpoint.pt")
    assert resumed.load_checkpoint()
    loaded = resumed.agent["loss"].state_dict()
    assert all(torch.equal(loaded[k], v) for k, v in saved["loss"].items())
    second = SACTrainer("Pendulum-v1", PENDULUM, run_dir, progress=False)
    result = second.train()
    return {"run_dir": run_dir, "first": first, "result": result, "trainer": second}


def test_pendulum_sac_learns_and_resumes(pendulum_run):
    first, result = pendulum_run["first"], pendulum_run["result"]
    assert first["step"] == 2000 and first["resumed_from"] is None
    assert result["resumed_from"] == 2000 and result["step"] == 4000
    assert len(pendulum_run["trainer"].buffer) == 4000
    steps = [e["step"] for e in result["evals"]]
    assert steps == list(range(0, 4001, 500))  # no evaluation lost or repeated across the resume
    assert result["evals"][0]["return_mean"] < -900  # the random initialisation is bad
    assert result["evals"][-1]["return_mean"] > -600  # and SAC learned within 4000 steps


def test_sac_config_rejects_bad_values():
    with pytest.raises(ValueError, match="total_steps"):
        SACConfig(total_steps=0)
    with pytest.raises(ValueError, match="init_random_steps"):
        SACConfig(init_random_steps=-1)


def test_select_snapshots_by_hand():
    rets = [(0, -10.0), (10, 40.0), (20, 80.0), (30, 110.0), (40, 150.0), (50, 130.0)]
    evals = [{"step": s, "return_mean": r} for s, r in rets]
    sel = select_snapshots(evals, target=100.0, n_replay=3)
    snaps = {k: v["step"] for k, v in sel["snapshots"].items()}
    assert snaps == {
        "random": 0,
        "medium": 30,
        "expert": 40,
        "replay_1": 0,
        "replay_2": 10,
        "replay_3": 20,
    }
    assert sel["medium_target_reached"]
    missed = select_snapshots(evals, target=1000.0)
    assert not missed["medium_target_reached"] and missed["snapshots"]["medium"]["step"] == 40
    with pytest.raises(ValueError, match="step-0"):
        select_snapshots(evals[1:], target=100.0)


def test_snapshot_policy_is_torchrl_tanh_normal(tmp_path):
    torch.manual_seed(0)
    net = make_actor_net(3, 2, (16, 16))
    low, high = torch.tensor([-2.0, -1.0]), torch.tensor([2.0, 3.0])
    save_snapshot(
        tmp_path / "a.pt",
        net,
        obs_dim=3,
        act_dim=2,
        hidden=(16, 16),
        action_low=low,
        action_high=high,
    )
    obs = np.array([0.3, -0.2, 0.5], np.float32)
    actor = make_actor(net, low, high)
    td = TensorDict({K.OBSERVATION: torch.as_tensor(obs).expand(20000, 3)}, [20000])
    with torch.no_grad(), set_interaction_type(InteractionType.RANDOM):
        torchrl_actions = actor(td)[K.ACTION]
    policy = SnapshotPolicy(tmp_path / "a.pt", seed=1)
    ours = np.stack([policy(obs) for _ in range(4000)])
    assert ((ours >= low.numpy()) & (ours <= high.numpy())).all()
    np.testing.assert_allclose(ours.mean(0), torchrl_actions.mean(0).numpy(), atol=0.05)
    np.testing.assert_allclose(ours.std(0), torchrl_actions.std(0).numpy(), rtol=0.1)
    again = SnapshotPolicy(tmp_path / "a.pt", seed=1)
    np.testing.assert_array_equal(again(obs), ours[0])  # seeded
    with pytest.raises(ValueError, match="expects 3"):
        policy(np.zeros(4, np.float32))
    with pytest.raises(FileNotFoundError, match="behavior.py"):
        SnapshotPolicy(tmp_path / "missing.pt")


def test_concat_datasets_keeps_episodes_contiguous():
    a = collect_dataset("Pendulum-v1", 450, seed=0, progress=False).data
    b = collect_dataset("Pendulum-v1", 250, seed=1, progress=False).data
    cat = concat_datasets([a, b])
    assert cat.shape == (700,)
    # Pendulum episodes are 200 steps: 3 in a (the last one cut at 50), 2 in b (the last cut)
    assert torch.equal(torch.unique(cat[K.EPISODE]), torch.arange(5))
    assert torch.equal(cat[K.EPISODE][450:], b[K.EPISODE] + 3)
    with pytest.raises(ValueError, match="at least one"):
        concat_datasets([])
    a[K.NEXT_DONE][-1] = False
    with pytest.raises(ValueError, match="finished trajectory"):
        concat_datasets([a, b])


def test_qualities_from_a_published_run(pendulum_run, tmp_path):
    root = tmp_path / "snapshots"
    entry = publish_run(pendulum_run["run_dir"], target=-600.0, n_replay=3, root=root)
    assert entry["medium_target_reached"] and entry["training_steps"] == 4000
    assert check_manifest(root) == []
    for quality in QUALITIES:
        ds = collect_quality(
            "Pendulum-v1",
            quality,
            1000,
            seed=3,
            root=root,
            path=tmp_path / f"{quality}.hdf5",
            progress=False,
        )
        back = read_d4rl(tmp_path / f"{quality}.hdf5")
        assert len(back) == 1000 and back.metadata["quality"] == quality
        assert back.metadata["seed"] == 3 and "torchrl" in back.metadata["versions"]
        assert ds.metadata["steps_per_s"] > 0
    medium = collect_quality("Pendulum-v1", "medium", 2000, seed=3, root=root, progress=False)
    snap = entry["snapshots"]["medium"]
    _assert_within_noise(medium.metadata, snap)
    with pytest.raises(ValueError, match="unknown quality"):
        collect_quality("Pendulum-v1", "good", 10, root=root)
    (root / snap["file"]).write_bytes(b"tampered")
    assert any("medium" in p for p in check_manifest(root))


def _assert_within_noise(meta: dict, snap: dict) -> None:
    """Within 4 standard errors, with one std for both samples: the larger of the two. The
    manifest's std comes from the 5 episodes that picked the snapshot, too few to estimate it
    (Pusher's medium: 1.49 on 5 episodes against 5.96 on 50), and the snapshot was picked as the
    first whose noisy evaluation passed the target, so its mean leans high as well."""
    n_a, n_b = meta["behavior_episodes"], snap["eval_episodes"]
    std = max(meta["behavior_return_std"], snap["return_std"])
    se = std * math.sqrt(1 / n_a + 1 / n_b)
    assert abs(meta["behavior_return_mean"] - snap["return_mean"]) <= 4 * se + 1e-6, (meta, snap)


def test_shipped_manifest_matches_files():
    manifest = load_manifest()
    assert set(MEDIUM_TARGETS) <= set(manifest), f"{SNAPSHOT_DIR} lacks an env's snapshots"
    assert check_manifest() == []
    for env_id, entry in manifest.items():
        assert {"random", "medium", "expert", "replay_1"} <= set(entry["snapshots"])
        assert entry["seed"] == 0 and entry["training_steps"] > 0
        for name, snap in entry["snapshots"].items():
            assert snap["bytes"] < MAX_SNAPSHOT_BYTES
            policy = SnapshotPolicy(snapshot_file(env_id, name))
            assert (policy.obs_dim, policy.act_dim) == env_dims(env_id)
            assert policy.info["step"] == snap["step"]


@pytest.mark.parametrize("env_id", sorted(MEDIUM_TARGETS))
def test_shipped_medium_dataset_return_matches_manifest(env_id):
    snap = load_manifest()[env_id]["snapshots"]["medium"]
    ds = collect_quality(env_id, "medium", 4000, seed=0, progress=False)
    assert ds.metadata["behavior_episodes"] >= 3
    _assert_within_noise(ds.metadata, snap)


def test_missing_env_in_manifest_is_a_clear_error(tmp_path):
    shutil.copytree(SNAPSHOT_DIR, tmp_path / "s", dirs_exist_ok=True)
    with pytest.raises(KeyError, match="recipes/behavior.py"):
        snapshot_file("Ant-v5", "medium", root=tmp_path / "s")


def _run_recipe(name: str, overrides: list[str], monkeypatch) -> None:
    """Run ``recipes/<name>.py`` in this process (hydra reads ``sys.argv``)."""
    import importlib.util
    import inspect
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "recipes" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    inspect.unwrap(module.main).__module__ = "__main__"  # hydra then finds config/ by the file
    monkeypatch.setattr(sys, "argv", [str(path), *overrides])
    module.main()


def test_recipes_smoke(tmp_path, monkeypatch, capsys):
    """recipes/behavior.py trains and publishes; recipes/collect.py suite mode uses the result."""
    root, out = tmp_path / "snapshots", tmp_path / "out"
    sac = "sac.total_steps=300 sac.init_random_steps=100 sac.eval_every=100 sac.hidden=[16,16]"
    sac += " sac.checkpoint_every=100 sac.batch_size=32 sac.eval_episodes=1 medium_target=-1e9"
    _run_recipe(
        "behavior",
        [
            "env=Pendulum-v1",
            *sac.split(),
            "publish=true",
            f"publish_root={root}",
            f"hydra.run.dir={out / 'train'}",
        ],
        monkeypatch,
    )
    summary = json.loads((out / "train" / "summary.json").read_text())
    assert summary["steps"] == 300 and summary["medium_target_reached"]
    assert (out / "train" / "run" / "checkpoint.pt").is_file() and check_manifest(root) == []
    assert (out / "train" / "learning_curve.png").stat().st_size > 10_000
    _run_recipe(
        "collect",
        [
            "suite=mujoco",
            "suite_envs=[Pendulum-v1]",
            "size=300",
            f"snapshot_root={root}",
            f"out_dir={out / 'data'}",
            f"hydra.run.dir={out / 'collect'}",
        ],
        monkeypatch,
    )
    summary = json.loads((out / "collect" / "summary.json").read_text())
    assert [d["quality"] for d in summary["datasets"]] == list(QUALITIES)
    assert len(list((out / "data").glob("pendulum-*-v5.hdf5"))) == 5
    table = (out / "collect" / "datasets.md").read_text().splitlines()
    assert len(table) == 2 + len(QUALITIES) and "| Pendulum-v1 | medium-replay | 300 |" in table[-1]
    logs = out / "collect" / "logs"  # the logger group: one scalar file per dataset and metric
    logged = {str(f.relative_to(logs)) for f in logs.rglob("*.csv")}
    assert any(f.endswith("Pendulum-v1/medium/return_mean.csv") for f in logged), logged
    with pytest.raises(SystemExit) as exit_:  # one line naming the setting, status 2
        _run_recipe("collect", ["suite=atari", f"hydra.run.dir={out / 'bad'}"], monkeypatch)
    assert exit_.value.code == 2
    assert "suite='atari': unknown" in capsys.readouterr().err


def _captured_figure(monkeypatch):
    """Keep the figure a plot writes, to read its lines back."""
    import matplotlib.figure

    figures = []
    real = matplotlib.figure.Figure.savefig

    def savefig(fig, path, **kwargs):
        figures.append(fig)
        return real(fig, path, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    return figures


def test_report_figure_of_runs(pendulum_run, tmp_path, monkeypatch):
    """The report draws each run's evaluation curve, its target and the published picks."""
    figures = _captured_figure(monkeypatch)
    evals = json.loads((pendulum_run["run_dir"] / "evals.json").read_text())["evals"]
    png = report_main([str(pendulum_run["run_dir"]), "--out", str(tmp_path / "c.png")])
    assert png.is_file() and len(figures) == 1
    (ax,) = figures[0].axes
    assert ax.get_title() == "Pendulum-v1"
    curve = next(line for line in ax.lines if line.get_label() == "evaluation return")
    assert curve.get_xdata().tolist() == [e["step"] for e in evals]
    assert curve.get_ydata().tolist() == [e["return_mean"] for e in evals]
    # two envs, one with a target: its dashed line and the medium / expert snapshot markers
    hand = [
        {"step": s, "return_mean": r, "return_std": 1.0, "snapshot": f"s{s}.pt"}
        for s, r in ((0, 10.0), (1000, 80.0), (2000, 120.0), (3000, 150.0))
    ]
    plot_learning_curves({"A-v0": hand, "B-v0": evals}, tmp_path / "d.png", targets={"A-v0": 100})
    a, b = figures[1].axes
    assert (a.get_title(), b.get_title()) == ("A-v0", "B-v0")
    lines = {line.get_label(): line for line in a.lines}
    assert list(lines["medium target 100"].get_ydata()) == [100, 100]
    picked = select_snapshots(hand, 100.0)["snapshots"]
    for name in ("medium", "expert"):
        point = (lines[name].get_xdata()[0], lines[name].get_ydata()[0])
        assert point == (picked[name]["step"], picked[name]["return_mean"])
    assert not any(line.get_label().startswith("medium") for line in b.lines)  # no target
    with pytest.raises(SystemExit, match="evals.json does not exist"):
        report_main([str(tmp_path / "nowhere")])
