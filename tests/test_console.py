"""A clean console: MuJoCo's settotalmass deprecation silenced (only it), log lines through
tqdm.write, a missing optional logger fails at start-up with one line naming the extra."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BAD_QPOS = (
    "import mujoco\n"
    'm = mujoco.MjModel.from_xml_string(\'<mujoco><worldbody><body><joint type="free"/>'
    '<geom size=".1"/></body></worldbody></mujoco>\')\n'
    "d = mujoco.MjData(m); d.qpos[0] = float('nan'); mujoco.mj_step(m, d)\n"
)


def _python(code: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter; stdout and stderr are the process's file descriptors,
    so MuJoCo's C-level printf is captured too."""
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=120
    )


def test_halfcheetah_twice_prints_no_settotalmass_warning_but_other_warnings_show(tmp_path):
    code = (
        "import torchrl_maple, gymnasium as gym\n"
        "for _ in range(2):\n"
        "    gym.make('HalfCheetah-v5').close()\n"
        "print('made')\n" + BAD_QPOS
    )
    proc = _python(code, tmp_path)
    assert proc.returncode == 0, proc.stderr
    console = proc.stdout + proc.stderr
    assert "made" in proc.stdout and "settotalmass" not in console
    assert "Nan, Inf or huge value in QPOS" in console  # another MuJoCo warning still shows
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_without_the_filter_mujoco_prints_the_warning(tmp_path):
    """The check above can fail: the same env creation, without the package, prints it."""
    proc = _python("import gymnasium as gym\ngym.make('HalfCheetah-v5').close()\n", tmp_path)
    assert "settotalmass" in proc.stdout + proc.stderr


def test_the_filter_hands_other_messages_to_the_previous_callback():
    import mujoco

    from torchrl_maple.console import _MujocoWarningFilter, silence_mujoco_settotalmass

    seen = []
    before = mujoco.get_mju_user_warning()
    try:
        mujoco.set_mju_user_warning(seen.append)
        assert silence_mujoco_settotalmass() and silence_mujoco_settotalmass()  # idempotent
        installed = mujoco.get_mju_user_warning()
        assert isinstance(installed, _MujocoWarningFilter) and installed.previous == seen.append
        installed("compiler attribute 'settotalmass' is deprecated and will be removed")
        installed("something else")
        assert seen == ["something else"]
    finally:
        mujoco.set_mju_user_warning(before)


def test_log_lines_go_through_tqdm_write(monkeypatch):
    import torchrl  # noqa: F401 - installs torchrl's console handler
    import tqdm

    from torchrl_maple.console import tqdm_logging

    written = []
    monkeypatch.setattr(tqdm.tqdm, "write", classmethod(lambda cls, s, **kw: written.append(s)))
    torchrl_log = logging.getLogger("torchrl")
    with tqdm_logging():
        torchrl_log.info("Initialized LazyTensorStorage")
    assert any("Initialized LazyTensorStorage" in line for line in written)
    written.clear()
    torchrl_log.info("after the block: the handler is back")
    assert written == []


def test_require_logger_names_the_extra(monkeypatch):
    import importlib.util

    from torchrl_maple.cli import MissingExtraError, require_logger

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a)
    )
    with pytest.raises(MissingExtraError, match=r"pip install torchrl_maple\[wandb\]"):
        require_logger("wandb")
    with pytest.raises(ValueError, match="logger=csv"):
        require_logger("tensorboardx")
    require_logger("csv")


def test_extras_in_pyproject_install_the_loggers():
    import tomllib

    from torchrl_maple.cli.loggers import LOGGER_EXTRAS

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    for module, extra in LOGGER_EXTRAS.values():
        assert module in extras[extra]


@pytest.mark.parametrize("recipe", ["maple", "train_world_model"])
def test_a_missing_logger_fails_at_start_up_in_one_line(tmp_path, recipe):
    """tensorboard made missing: the recipe exits before it collects any data."""
    code = (
        "import importlib.util, runpy, sys\n"
        "real = importlib.util.find_spec\n"
        "importlib.util.find_spec = lambda n, *a: None if n == 'tensorboard' else real(n, *a)\n"
        f"sys.argv = ['{recipe}.py', 'dataset=smoke', 'logger=tensorboard',\n"
        f"            'hydra.run.dir={tmp_path}']\n"
        f"runpy.run_path('{ROOT / 'recipes' / recipe}.py', run_name='__main__')\n"
    )
    proc = _python(code, ROOT)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [
        "error: logger='tensorboard': needs the 'tensorboard' package, which is not installed. "
        "Fix: pip install torchrl_maple[tensorboard] (or choose logger=csv)"
    ]
    assert not list(tmp_path.glob("*.hdf5"))  # no data was collected


def test_every_recipe_that_logs_has_the_logger_group():
    """`logger=tensorboard` composes in each recipe (hydra's compose API, in-process)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
        for recipe in ("maple", "train_world_model", "behavior", "treasure", "collect", "offline"):
            cfg = compose(recipe, overrides=["logger=tensorboard"])
            assert cfg.logger.type == "tensorboard", recipe


def test_train_world_model_logs_to_tensorboard(tmp_path):
    """`logger=tensorboard` in recipes/train_world_model.py (it used to fail: no such group)."""
    pytest.importorskip("tensorboard")
    cmd = [
        sys.executable,
        str(ROOT / "recipes" / "train_world_model.py"),
        "dataset=smoke",
        "dataset.generate_size=1200",
        "world_model=smoke",
        "world_model.max_epochs=1",
        "logger=tensorboard",
        "progress=false",
        f"hydra.run.dir={tmp_path}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert list((tmp_path / "logs").rglob("events.out.tfevents.*"))


def test_recipes_show_torchrl_warnings_but_not_its_info_lines(monkeypatch):
    import torchrl  # noqa: F401 - installs torchrl's console handler
    import tqdm

    from torchrl_maple.console import tqdm_logging

    written = []
    monkeypatch.setattr(tqdm.tqdm, "write", classmethod(lambda cls, s, **kw: written.append(s)))
    monkeypatch.delenv("RL_LOGGING_LEVEL", raising=False)
    torchrl_log = logging.getLogger("torchrl")
    with tqdm_logging(quiet_torchrl=True):
        torchrl_log.info("check_env_specs succeeded!")
        torchrl_log.warning("a real warning")
    assert not any("check_env_specs" in line for line in written)
    assert any("a real warning" in line for line in written)
    written.clear()
    monkeypatch.setenv("RL_LOGGING_LEVEL", "INFO")  # the user's choice wins
    with tqdm_logging(quiet_torchrl=True):
        torchrl_log.info("Initialized LazyTensorStorage")
    assert any("Initialized LazyTensorStorage" in line for line in written)
