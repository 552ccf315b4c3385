"""bench/vs_d3rlpy.py checks every argument before any work: a bad algorithm, library, seed,
count, task, env or file, or d3rlpy missing, is one line naming the flag, with exit status 2,
and the dataset is never read."""

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("vs_d3rlpy_args", ROOT / "bench" / "vs_d3rlpy.py")
vs_d3rlpy = importlib.util.module_from_spec(spec)
spec.loader.exec_module(vs_d3rlpy)


@pytest.fixture
def dataset(tmp_path, monkeypatch):
    """A file that exists; reading it fails the test (the checks come first)."""
    path = tmp_path / "data.hdf5"
    path.write_bytes(b"not read")

    def never(*_args, **_kwargs):
        raise AssertionError("the dataset was read before the arguments were checked")

    monkeypatch.setattr(vs_d3rlpy, "read_d4rl", never)
    return str(path)


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--algos", "sac"], "--algos"),
        (["--algos", "bc,bc"], "--algos"),
        (["--libs", "sb3"], "--libs"),
        (["--seeds", "one"], "--seeds"),
        (["--seeds", "0,-1"], "--seeds"),
        (["--seeds", "1,1"], "--seeds"),
        (["--episodes", "0"], "--episodes"),
        (["--updates", "15", "--eval-every", "10"], "--updates"),
        (["--cost-only"], "--cost-updates"),
        (["--task", "no-such-task", "--libs", "ours", "--algos", "bc"], "--task"),
        (["--env", "NoSuchEnv-v9", "--libs", "ours", "--algos", "bc"], "--env"),
    ],
)
def test_bad_argument_is_one_line_exit_2(argv, flag, dataset, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        vs_d3rlpy.main(["--dataset", dataset, "--out", str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.startswith(f"error: {flag}=") and err.count("\n") == 1 and "Fix:" in err
    assert not (tmp_path / "out").exists()


def test_missing_dataset_names_the_flag(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        vs_d3rlpy.main(["--dataset", str(tmp_path / "missing.hdf5"), "--libs", "ours"])
    assert exc.value.code == 2 and "--dataset" in capsys.readouterr().err


def test_missing_d3rlpy_is_reported_before_our_runs(dataset, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "d3rlpy", None)  # import d3rlpy -> ImportError
    with pytest.raises(SystemExit) as exc:
        vs_d3rlpy.main(["--dataset", dataset, "--algos", "bc", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "d3rlpy is not installed" in err and "--libs ours" in err


def test_task_settings_compose_for_every_algo():
    for algo in vs_d3rlpy.ALGOS:
        assert "gamma" in vs_d3rlpy.our_hparams(algo, "walker2d-medium") or algo == "bc"
    # the task's file over the algo's: CORL's hopper-medium IQL takes tau 0.001, the algo 0.005
    assert vs_d3rlpy.our_hparams("iql", "hopper-medium")["tau"] == 0.001
    assert vs_d3rlpy.our_hparams("iql", None)["tau"] == 0.005


def test_comma_names_keeps_the_order_and_strips_spaces():
    from torchrl_maple.errors import UnknownNameError
    from torchrl_maple.ranges import comma_names

    assert comma_names("--algos", "cql, bc", ("bc", "cql")) == ["cql", "bc"]
    with pytest.raises(UnknownNameError, match="unknown \\['iq'\\]"):
        comma_names("--algos", "iq", ("iql",))
