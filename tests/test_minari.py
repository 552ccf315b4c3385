"""Minari datasets in and out: a real ``minari.DataCollector`` dataset read back step for step,
HDF5 -> Minari -> HDF5 unchanged, TorchRL's ``MinariExperienceReplay``, the convert CLI, the
recipes on a ``minari:`` dataset, normalized scores from Minari's references, bad input."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from torchrl_maple import keys as K
from torchrl_maple.data import (
    DatasetError,
    collect_dataset,
    dataset_reference,
    normalized_score,
    read_d4rl,
    read_minari,
    score_reference,
    write_d4rl,
    write_minari,
)
from torchrl_maple.data.convert import main as convert_main
from torchrl_maple.data.convert import read_dataset
from torchrl_maple.errors import ConfigError

pytest.importorskip("minari")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    """An empty ``MINARI_DATASETS_PATH`` for the test."""
    root = tmp_path / "minari"
    root.mkdir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def _tree_map(fn, tree, *rest):
    """``jax.tree_util.tree_map`` for what ``EpisodeBuffer.add_step_data`` passes: dicts,
    tuples and lists are nodes, ``None`` is empty, anything else (an array, a number) a leaf."""
    if isinstance(tree, dict):
        return {k: _tree_map(fn, v, *(r[k] for r in rest)) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(_tree_map(fn, v, *(r[i] for r in rest)) for i, v in enumerate(tree))
    return None if tree is None else fn(tree, *rest)


@contextlib.contextmanager
def _jax_tree_util(monkeypatch):
    """minari's ``DataCollector`` needs ``jax.tree_util.tree_map`` (``minari[create]``) to
    append a step; without jax installed, a stand-in for the collection only (torchrl checks
    ``find_spec("jax")`` at import, so the stand-in is removed again right after)."""
    jax, tree_util = types.ModuleType("jax"), types.ModuleType("jax.tree_util")
    tree_util.tree_map = _tree_map
    jax.tree_util = tree_util
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "jax", jax)
        m.setitem(sys.modules, "jax.tree_util", tree_util)
        yield


def _collect_with_minari(monkeypatch, dataset_id: str, steps: int = 2000, limit: int = 15):
    """Random actions in Hopper-v5 through ``minari.DataCollector`` (episodes cut at ``limit``
    steps: terminations and truncations), and the steps as recorded here."""
    import gymnasium as gym
    from minari import DataCollector

    rec = {k: [] for k in ("obs", "act", "rew", "next_obs", "term", "trunc")}
    with _jax_tree_util(monkeypatch):
        env = DataCollector(gym.make("Hopper-v5", max_episode_steps=limit))
        env.action_space.seed(0)
        obs, _ = env.reset(seed=0)
        for _ in range(steps):
            action = env.action_space.sample()
            next_obs, reward, term, trunc, _ = env.step(action)
            for key, value in zip(rec, (obs, action, reward, next_obs, term, trunc)):
                rec[key].append(value)
            obs = env.reset()[0] if term or trunc else next_obs
        env.create_dataset(dataset_id, algorithm_name="random")
        env.close()
    rec = {k: np.asarray(v) for k, v in rec.items()}
    rec["trunc"][-1] |= not rec["term"][-1]  # DataCollector truncates the unfinished episode
    return rec


def test_datacollector_dataset_reads_back_step_for_step(minari_root, monkeypatch):
    rec = _collect_with_minari(monkeypatch, "test/hopper/random-v0")
    ds = read_minari("test/hopper/random-v0")
    td = ds.data
    assert len(ds) == 2000 and ds.env_id == "Hopper-v5"
    assert ds.metadata["behavior_policy"] == "random" and ds.info["format"] == "minari"
    f32 = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
    assert torch.equal(td[K.OBSERVATION], f32(rec["obs"]))
    assert torch.equal(td[K.ACTION], f32(rec["act"]))
    assert torch.equal(td[K.NEXT_REWARD].reshape(-1), f32(rec["rew"]))
    # the true next state everywhere, also after a termination or a truncation
    assert torch.equal(td[K.NEXT_OBSERVATION], f32(rec["next_obs"]))
    term, trunc = torch.as_tensor(rec["term"]), torch.as_tensor(rec["trunc"])
    trunc &= ~term  # as read_d4rl: an end is a truncation only when it is not a termination
    assert term.any() and trunc.sum() > 1  # both kinds of ends happen in these episodes
    assert torch.equal(td[K.NEXT_TERMINATED].reshape(-1), term)
    assert torch.equal(td[K.NEXT_TRUNCATED].reshape(-1), trunc)
    ends = (term | trunc).nonzero().reshape(-1)
    assert td[K.EPISODE].max().item() + 1 == len(ends) == ds.info["episodes"]
    starts = torch.cat([torch.tensor([0]), ends[:-1] + 1])
    assert (td[K.STEP_COUNT][starts] == 0).all() and (td[K.PREV_ACTION][starts] == 0).all()
    assert torch.equal(td[K.PREV_ACTION][1], td[K.ACTION][0]) or 1 in starts.tolist()


def test_path_and_prefix_name_the_same_dataset(minari_root, tmp_path):
    data = collect_dataset("Hopper-v5", 120, seed=2, progress=False)
    folder = write_minari(data, "local/hopper/tiny-v0")
    assert folder == minari_root / "local" / "hopper" / "tiny-v0"
    for spec in (f"minari:{folder}", str(folder / "data"), "minari:local/hopper/tiny-v0"):
        assert (read_minari(spec).data == data.data).all()
    # read_dataset: either format from what a run's dataset.path names
    assert read_dataset(folder).info["format"] == "minari"
    assert read_dataset("minari:local/hopper/tiny-v0").info["format"] == "minari"
    write_d4rl(tmp_path / "tiny.hdf5", data)
    assert (read_dataset(tmp_path / "tiny.hdf5").data == data.data).all()


def test_hdf5_to_minari_to_hdf5_unchanged(minari_root, tmp_path):
    import minari

    src = tmp_path / "hopper-random.hdf5"
    collect_dataset("Hopper-v5", 600, seed=3, path=src, progress=False)
    assert convert_main([str(src), "local/hopper/random-v0"]) == 0
    back = tmp_path / "back.hdf5"
    assert convert_main(["minari:local/hopper/random-v0", str(back)]) == 0
    with h5py.File(src) as a, h5py.File(back) as b:
        keys = ("observations", "actions", "rewards", "terminals", "timeouts", "next_observations")
        for key in keys:
            assert a[key].dtype == b[key].dtype and np.array_equal(a[key][()], b[key][()]), key
        assert sorted(a["metadata"]) == sorted(b["metadata"])
        for key in a["metadata"]:
            assert a["metadata"][key][()] == b["metadata"][key][()], key
    one, two = read_d4rl(src), read_d4rl(back)
    assert (one.data == two.data).all() and one.metadata == two.metadata
    # a real Minari dataset: minari lists it, recovers the env, keeps the behaviour policy
    mds = minari.load_dataset("local/hopper/random-v0")
    assert mds.recover_environment().spec.id == "Hopper-v5"
    assert mds.total_steps == 600 and mds.total_episodes == int(one.data[K.EPISODE].max()) + 1
    assert mds.storage.metadata["algorithm_name"] == "random"
    assert "local/hopper/random-v0" in minari.list_local_datasets()


def _torchrl_replay(dataset_id: str, root: Path, **kwargs):
    from torchrl.data.datasets import MinariExperienceReplay

    return MinariExperienceReplay(dataset_id, batch_size=8, root=str(root), **kwargs)


def test_torchrl_minari_experience_replay_reads_it_offline(minari_root, tmp_path):
    data = collect_dataset("Hopper-v5", 300, seed=4, progress=False)
    write_minari(data, "local/hopper/trl-v0")
    # torchrl 0.14: offline only with load_from_local_minari (it reads MINARI_DATASETS_PATH)
    first = _torchrl_replay("local/hopper/trl-v0", tmp_path / "trl", load_from_local_minari=True)
    again = _torchrl_replay("local/hopper/trl-v0", tmp_path / "trl", download=False)
    for rb in (first, again):
        sample = rb[: len(rb)]
        assert len(rb) == 300
        assert sample[K.OBSERVATION].shape == data.data[K.OBSERVATION].shape
        assert sample[K.ACTION].shape == data.data[K.ACTION].shape
        assert sample[K.NEXT_TERMINATED].shape == data.data[K.NEXT_TERMINATED].shape
    assert again.metadata["env_spec"]["id"] == "Hopper-v5"


@pytest.mark.xfail(
    strict=True,
    reason="torchrl 0.14.1 MinariExperienceReplay fills its data, then keeps memmap_like() "
    "of it: the right structure with zeros (docs/minari.md)",
)
def test_torchrl_minari_experience_replay_values(minari_root, tmp_path):
    data = collect_dataset("Hopper-v5", 300, seed=4, progress=False)
    write_minari(data, "local/hopper/trl-v0")
    rb = _torchrl_replay("local/hopper/trl-v0", tmp_path / "trl", load_from_local_minari=True)
    assert torch.equal(rb[: len(rb)][K.OBSERVATION], data.data[K.OBSERVATION])


# --------------------------------------------------------------------------- scores


def test_normalized_score_uses_minari_references(minari_root):
    data = collect_dataset("Hopper-v5", 100, seed=5, progress=False)
    data.metadata.update(ref_min_score=-10.0, ref_max_score=990.0)
    write_minari(data, "local/hopper/refs-v0")
    meta = read_minari("local/hopper/refs-v0").metadata
    assert dataset_reference(meta) == (-10.0, 990.0)
    assert score_reference(meta, "Hopper-v5") == "minari"
    # hand: 100 * (490 - (-10)) / (990 - (-10)) = 50
    assert normalized_score(490.0, "Hopper-v5", dataset_reference(meta)) == pytest.approx(50.0)
    assert score_reference({}, "Hopper-v5") == "d4rl"
    assert score_reference({}, "HumanoidStandup-v5") is None
    import minari  # Minari's own score is the same on its 0-1 scale

    assert minari.get_normalized_score(minari.load_dataset("local/hopper/refs-v0"), 490.0) == 0.5


# --------------------------------------------------------------------------- bad input


def test_missing_id_names_the_root_and_the_local_ids(minari_root):
    write_minari(collect_dataset("Hopper-v5", 50, seed=6, progress=False), "local/hopper/a-v0")
    with pytest.raises(DatasetError) as err:
        read_minari("mujoco/hopper/medium-v0")
    msg = str(err.value)
    assert "MINARI_DATASETS_PATH" in msg and str(minari_root) in msg
    assert "local/hopper/a-v0" in msg and "mujoco/hopper/medium-v0" in msg


def test_bad_path_is_a_dataset_error(minari_root, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="not a Minari dataset folder"):
        read_minari(tmp_path / "empty")
    with pytest.raises(DatasetError, match="local datasets: none"):
        read_minari("minari:nothing/here-v0")
    with pytest.raises(DatasetError, match="empty Minari dataset id"):
        read_minari("minari:")


def test_unknown_env_id_names_the_env(minari_root):
    folder = write_minari(
        collect_dataset("Hopper-v5", 50, seed=7, progress=False), "local/hopper/env-v0"
    )
    meta_file = folder / "data" / "metadata.json"
    meta = json.loads(meta_file.read_text())
    spec = json.loads(meta["env_spec"])
    spec["id"] = "NoSuchEnv-v0"
    meta["env_spec"] = json.dumps(spec)
    meta.pop("torchrl_maple_metadata")  # not written here: the env id comes from the spec
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="'NoSuchEnv-v0' cannot be made"):
        read_minari("local/hopper/env-v0")
    # the right env given explicitly reads it
    assert read_minari("local/hopper/env-v0", env_id="Hopper-v5").env_id == "Hopper-v5"


def test_write_refuses_an_existing_id_a_bad_id_and_a_broken_trajectory(minari_root):
    data = collect_dataset("Hopper-v5", 60, seed=8, progress=False)
    write_minari(data, "local/hopper/w-v0")
    with pytest.raises(ConfigError, match="exists"):
        write_minari(data, "local/hopper/w-v0")
    write_minari(data, "local/hopper/w-v0", overwrite=True)  # replaced in one move
    assert read_minari("local/hopper/w-v0").data.shape == (60,)
    with pytest.raises(ConfigError, match="not a Minari id"):
        write_minari(data, "no version")
    broken = data.data.clone()
    broken[K.NEXT_OBSERVATION][0] += 1.0  # row 0's next state is no longer row 1's state
    if broken[K.EPISODE][0] == broken[K.EPISODE][1]:
        with pytest.raises(DatasetError, match="row 0's next state"):
            write_minari(type(data)(broken, dict(data.metadata)), "local/hopper/b-v0")
    assert not (minari_root / "local" / "hopper" / "b-v0").exists()
    assert not [p for p in minari_root.iterdir() if p.name.startswith(".")]  # no temp left


def test_convert_bad_arguments_exit_2_with_one_line(minari_root, tmp_path, capsys):
    src = tmp_path / "a.hdf5"
    write_d4rl(src, collect_dataset("Hopper-v5", 40, seed=9, progress=False))
    cases = [
        [str(src), str(tmp_path / "b.hdf5")],  # two D4RL files
        [str(tmp_path / "missing.hdf5"), "local/x/y-v0"],  # no such file
        ["local/x/none-v0", str(tmp_path / "c.hdf5")],  # no such Minari id
        [str(src), "no version"],  # a bad id
    ]
    for argv in cases:
        assert convert_main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, err
    assert convert_main([str(src)]) == 2  # DST missing: argparse's error, on one line
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "dst" in err and err.count("\n") == 1, err


# --------------------------------------------------------------------------- recipes


def _recipe(script: str, root: Path, *overrides: str) -> dict:
    out = root.parent / f"run_{script}"
    cmd = [sys.executable, str(ROOT / "recipes" / script), "progress=false", *overrides]
    env = {**os.environ, "MINARI_DATASETS_PATH": str(root)}
    proc = subprocess.run(
        [*cmd, f"hydra.run.dir={out}"], capture_output=True, text=True, timeout=300, env=env
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "summary.json").read_text())


@pytest.fixture
def hopper_minari(minari_root):
    data = collect_dataset("Hopper-v5", 2000, seed=10, progress=False)
    data.metadata.update(ref_min_score=-20.0, ref_max_score=3000.0)
    write_minari(data, "local/hopper/random-v0")
    return minari_root


def test_maple_smoke_on_a_minari_dataset(hopper_minari):
    s = _recipe(
        "maple.py", hopper_minari, "+experiment=smoke", "dataset.path=minari:local/hopper/random-v0"
    )
    assert s["env_id"] == "Hopper-v5" and s["task"] == "hopper-random"
    assert s["score_reference"] == "minari" and s["epochs"] == 2
    low, high = -20.0, 3000.0
    assert s["last_normalized_score"] == pytest.approx(
        100 * (s["last_return"] - low) / (high - low)
    )


@pytest.mark.slow
def test_hidden_states_reads_the_minari_dataset_of_a_run(hopper_minari):
    _recipe(
        "maple.py",
        hopper_minari,
        "+experiment=smoke",
        "dataset=minari",
        "dataset.id=local/hopper/random-v0",
    )
    # the run names its dataset (the folder): recipes/hidden_states.py reads it back from there
    run = hopper_minari.parent / "run_maple.py"
    cmd = [sys.executable, str(ROOT / "recipes" / "hidden_states.py"), f"run_dir={run}"]
    env = {**os.environ, "MINARI_DATASETS_PATH": str(hopper_minari)}
    proc = subprocess.run([*cmd, "num_states=200"], capture_output=True, text=True, env=env)
    assert proc.returncode == 0 and (run / "hidden_states.json").exists(), proc.stderr[-3000:]


def test_bc_smoke_on_the_minari_dataset_group(hopper_minari):
    s = _recipe(
        "offline.py",
        hopper_minari,
        "algo=bc",
        "budget=smoke",
        "dataset=minari",
        "dataset.id=local/hopper/random-v0",
    )
    assert s["algo"] == "bc" and s["env_id"] == "Hopper-v5" and s["score_reference"] == "minari"
    assert s["dataset"] == str(hopper_minari / "local" / "hopper" / "random-v0")


def test_collect_recipe_writes_a_minari_dataset(minari_root, tmp_path):
    import minari

    cmd = [sys.executable, str(ROOT / "recipes" / "collect.py"), "env=Hopper-v5", "quality=medium"]
    cmd += ["size=2000", "format=minari", "out=local/hopper/medium-v0", f"hydra.run.dir={tmp_path}"]
    env = {**os.environ, "MINARI_DATASETS_PATH": str(minari_root)}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ds = read_minari("local/hopper/medium-v0")
    assert len(ds) == 2000 and ds.env_id == "Hopper-v5"
    # the metadata the project writes today: quality, behaviour policy, seed, versions
    assert ds.metadata["quality"] == "medium" and ds.metadata["seed"] == 0
    assert ds.metadata["behavior_policy"] and "torch" in ds.metadata["versions"]
    mds = minari.load_dataset("local/hopper/medium-v0")
    assert mds.recover_environment().spec.id == "Hopper-v5"
    assert mds.storage.metadata["algorithm_name"] == ds.metadata["behavior_policy"]


def test_read_d4rl_checks_apply_nan_and_env_fit(minari_root):
    data = collect_dataset("Hopper-v5", 80, seed=11, progress=False)
    write_minari(data, "local/hopper/fit-v0")
    with pytest.raises(DatasetError, match="does not match env 'HalfCheetah-v5'"):
        read_minari("local/hopper/fit-v0", env_id="HalfCheetah-v5")  # 11 != 17 dims
    bad = data.data.clone()
    bad[K.NEXT_REWARD][5] = float("nan")
    write_minari(type(data)(bad, dict(data.metadata)), "local/hopper/nan-v0")
    with pytest.raises(DatasetError, match=r"\[rewards\]: NaN or inf values .* row 5"):
        read_minari("local/hopper/nan-v0")
