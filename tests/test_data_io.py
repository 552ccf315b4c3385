"""D4RL-format reading and writing: boundaries, terminal next states, round trips, bad input."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch

from torchrl_maple import keys as K
from torchrl_maple.data import DatasetError, read_d4rl, write_d4rl


def _handmade(n_obs: int = 3, n_act: int = 2):
    """Ten steps: a terminal at 3, a timeout at 6, a next-state mismatch between 8 and 9."""
    obs = np.arange(10 * n_obs, dtype=np.float32).reshape(10, n_obs)
    next_obs = obs + 0.5
    next_obs[:-1] = obs[1:]  # consecutive inside trajectories
    next_obs[3] = [-7.0] * n_obs  # a real terminal's true next state
    next_obs[6] = [-8.0] * n_obs  # after a timeout
    next_obs[8] = [-9.0] * n_obs  # mismatch with obs[9]: a boundary with no flag
    arrays = {
        "observations": obs,
        "next_observations": next_obs,
        "actions": np.arange(10 * n_act, dtype=np.float32).reshape(10, n_act) / 10,
        "rewards": np.arange(10, dtype=np.float32),
        "terminals": np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 0], bool),
        "timeouts": np.array([0, 0, 0, 0, 0, 0, 1, 0, 0, 0], bool),
    }
    return arrays


def _write(path, arrays, metadata=None):
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            f.create_dataset(key, data=value)
        for key, value in (metadata or {}).items():
            f.create_dataset(f"metadata/{key}", data=value)
    return path


def test_boundaries_and_terminal_next_state(tmp_path):
    arrays = _handmade()
    ds = read_d4rl(_write(tmp_path / "h.hdf5", arrays, {"env_id": "toy"}))
    td = ds.data
    assert td[K.EPISODE].tolist() == [0, 0, 0, 0, 1, 1, 1, 2, 2, 3]
    assert td[K.STEP_COUNT].tolist() == [0, 1, 2, 3, 0, 1, 2, 0, 1, 0]
    # the real terminal keeps its true next state (TorchRL's loader would zero it)
    assert td[K.NEXT_OBSERVATION][3].tolist() == [-7.0, -7.0, -7.0]
    assert td[K.NEXT_TERMINATED].reshape(-1).nonzero().reshape(-1).tolist() == [3]
    assert td[K.NEXT_TRUNCATED].reshape(-1).nonzero().reshape(-1).tolist() == [6, 8, 9]
    assert torch.equal(td[K.NEXT_DONE], td[K.NEXT_TERMINATED] | td[K.NEXT_TRUNCATED])
    # previous action: zeros at each trajectory start, else the action before
    starts = [0, 4, 7, 9]
    assert (td[K.PREV_ACTION][starts] == 0).all()
    assert torch.equal(td[K.PREV_ACTION][5], td[K.ACTION][4])
    assert td[K.NEXT_REWARD].shape == (10, 1) and td[K.OBSERVATION].dtype == torch.float32
    assert ds.metadata["env_id"] == "toy" and ds.info["dropped_last_steps"] == 0


def test_without_next_observations_drops_unknown_last_steps(tmp_path):
    arrays = _handmade()
    del arrays["next_observations"]
    ds = read_d4rl(_write(tmp_path / "h.hdf5", arrays))
    td = ds.data
    # boundaries come from terminals and timeouts only: [0..3], [4..6], [7..9]; each last step
    # has no known next state and is dropped
    assert ds.info["dropped_last_steps"] == 3
    assert td[K.OBSERVATION][:, 0].tolist() == [0.0, 3.0, 6.0, 12.0, 15.0, 21.0, 24.0]
    assert td[K.EPISODE].tolist() == [0, 0, 0, 1, 1, 2, 2]
    assert torch.equal(td[K.NEXT_OBSERVATION][0], torch.tensor(arrays["observations"][1]))
    # the terminal step 3 was dropped, so no step is terminated; each new last step is truncated
    assert not td[K.NEXT_TERMINATED].any()
    assert td[K.NEXT_TRUNCATED].reshape(-1).nonzero().reshape(-1).tolist() == [2, 4, 6]


def test_write_then_read_round_trip(tmp_path):
    ds = read_d4rl(_write(tmp_path / "h.hdf5", _handmade()))
    metadata = {"env_id": "toy", "seed": 3, "versions": {"torch": "x"}}
    write_d4rl(tmp_path / "copy.hdf5", ds.data, metadata)
    again = read_d4rl(tmp_path / "copy.hdf5")
    assert (again.data == ds.data).all()
    assert again.metadata == metadata
    with h5py.File(tmp_path / "copy.hdf5") as f:
        assert f["observations"].compression == "gzip"
        assert "next_observations" in f and "metadata" in f


def test_missing_file_and_not_hdf5(tmp_path):
    with pytest.raises(DatasetError, match="nope.hdf5.*file not found"):
        read_d4rl(tmp_path / "nope.hdf5")
    text = tmp_path / "text.hdf5"
    text.write_text("hello")
    with pytest.raises(DatasetError, match="not an HDF5 file"):
        read_d4rl(text)


@pytest.mark.parametrize(
    ("mutate", "key", "problem"),
    [
        (lambda a: a.pop("rewards"), "rewards", "missing key"),
        (lambda a: a.update(actions=a["actions"][:7]), "actions", "length 7 differs"),
        (lambda a: a["observations"].__setitem__((4, 1), np.nan), "observations", "NaN or inf"),
        (lambda a: a["rewards"].__setitem__(2, np.inf), "rewards", "NaN or inf .*row 2"),
    ],
)
def test_bad_input_names_key(tmp_path, mutate, key, problem):
    arrays = _handmade()
    mutate(arrays)
    path = _write(tmp_path / "bad.hdf5", arrays)
    with pytest.raises(DatasetError, match=rf"bad.hdf5 \[{key}\]: {problem}") as err:
        read_d4rl(path)
    assert isinstance(err.value, ValueError)


def test_empty_dataset(tmp_path):
    arrays = {k: v[:0] for k, v in _handmade().items()}
    with pytest.raises(DatasetError, match="empty dataset"):
        read_d4rl(_write(tmp_path / "empty.hdf5", arrays))


def test_dims_must_match_named_env(tmp_path):
    path = _write(tmp_path / "h.hdf5", _handmade(n_obs=3, n_act=2))
    # Pendulum-v1: observation dim 3 (matches), action dim 1 (does not)
    with pytest.raises(DatasetError, match=r"\[actions\]: dimension 2 does not match env"):
        read_d4rl(path, env_id="Pendulum-v1")
    with pytest.raises(DatasetError, match=r"\[observations\]: dimension 3 .*\(expects 17\)"):
        read_d4rl(path, env_id="halfcheetah-medium-v2")
