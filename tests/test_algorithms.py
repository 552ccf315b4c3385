"""The one registry of algorithms (torchrl_maple.algorithms): what reads it, and adding one."""

from __future__ import annotations

from pathlib import Path

import pytest

from torchrl_maple import algorithms as A
from torchrl_maple.errors import UnknownNameError

ROOT = Path(__file__).resolve().parents[1]


def test_every_algo_config_has_an_entry_and_every_entry_a_config():
    configs = sorted(p.stem for p in (ROOT / "recipes" / "config" / "algo").glob("*.yaml"))
    assert configs == sorted(A.algorithm_names())
    for entry in A.algorithms():
        assert (ROOT / entry.config).is_file()
        assert entry.recipe == ("maple" if entry.kind == A.MODEL_BASED else "offline")
    assert A.algorithm_names(A.MODEL_FREE) == ("iql", "cql", "td3bc", "bc")


def test_the_readers_of_the_registry():
    from torchrl_maple.baselines import BASELINES, DEFAULTS
    from torchrl_maple.deploy import table5
    from torchrl_maple.report import _ordered

    assert A.algorithm_names(A.MODEL_FREE) == BASELINES
    assert sorted(DEFAULTS) == sorted(BASELINES) and DEFAULTS["iql"]["expectile"] == 0.7
    assert [A.display_name(a) for a in ("maple", "td3bc", "sac")] == ["MAPLE-20", "TD3+BC", "sac"]
    assert _ordered(["bc", "zz", "mopo", "maple"]) == ["maple", "mopo", "bc", "zz"]
    assert not hasattr(table5, "ALGO_LABELS")
    with pytest.raises(UnknownNameError, match="algo='sac': unknown algorithm"):
        A.get_algorithm("sac")


@pytest.fixture()
def bc2():
    """A model-free algorithm added by registration alone: BC's builder under another name."""

    def build(obs_dim, action_dim, low, high, norm, hp):
        from torchrl_maple.baselines.losses import _bc

        baseline = _bc(obs_dim, action_dim, low, high, norm, hp)
        baseline.name = "bc2"
        return baseline

    entry = A.register(
        A.Algorithm(
            "bc2", "BC-2", A.MODEL_FREE, build, {"actor_lr": 1e-3, "hidden": [8]}, "deterministic"
        )
    )
    yield entry
    A._REGISTRY.pop("bc2")


def test_a_registered_algorithm_is_built_checked_and_deployed(bc2):
    from torchrl_maple.baselines import DEFAULTS, make_baseline
    from torchrl_maple.baselines.hparams import check_hparams
    from torchrl_maple.deploy.spec import _READERS
    from torchrl_maple.errors import ConfigError

    b = make_baseline("bc2", 3, 1, hparams={"hidden": [4]})
    assert b.name == "bc2" and b.hparams == {"actor_lr": 1e-3, "hidden": [4]}
    assert DEFAULTS["bc2"] == {"actor_lr": 1e-3, "hidden": [8]}
    check_hparams("bc2", {"actor_lr": 0.01})
    with pytest.raises(ConfigError, match="algo.hparams"):
        check_hparams("bc2", {"expectile": 0.5})
    assert "bc2" in _READERS  # load_policy reads its checkpoints
    assert A.display_name("bc2") == "BC-2" and A.sort_key("bc2") > A.sort_key("bc")
