"""bench/baselines.py: one JSON object whose phases add up to each path's ms per update, for the
sequential TD3+BC update as for the one-step ones; bad arguments exit 2."""

import importlib.util
import logging
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("bench_baselines", ROOT / "bench" / "baselines.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


@pytest.fixture(autouse=True)
def _torchrl_log_level():
    """The bench's ``main`` quiets torchrl's logger for its one-JSON stdout; give it back."""
    logger = logging.getLogger("torchrl")
    level = logger.level
    yield
    logger.setLevel(level)


def test_phases_add_up_for_each_path(capsys):
    out = bench.main(["--updates", "4", "--warmup", "1", "--algos", "td3bc,bc"])
    assert capsys.readouterr().out.count("\n") == 1  # stdout: the JSON alone
    assert out["threads"] == 1 and set(out["results"]) == {"td3bc", "bc"}
    for res in out["results"].values():
        for path in ("reference", "lean"):
            split = res[path]
            assert set(split) == {"ms_per_update", *bench.PHASES}
            assert all(split[p] >= 0 for p in bench.PHASES)
            total = sum(split[p] for p in bench.PHASES)
            assert split["ms_per_update"] == pytest.approx(total, abs=0.01)
        ratio = res["lean"]["ms_per_update"] / res["reference"]["ms_per_update"]
        assert res["lean_over_reference"] == pytest.approx(ratio, abs=1e-3)


@pytest.mark.parametrize("argv", [["--updates", "0"], ["--warmup", "-1"]])
def test_bad_counts_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        bench.main(argv)
    assert exc.value.code == 2 and "--updates" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--algos", "sac"], "--algos"),
        (["--paths", "fast"], "--paths"),
        (["--algos", "bc,bc"], "--algos"),
    ],
)
def test_bad_names_exit_2_before_any_update(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        bench.main(["--updates", "1", *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith(f"error: {flag}=") and err.count("\n") == 1
