"""Shared fixtures: small datasets made on the fly."""

from __future__ import annotations

import logging
import sys

import pytest
import torch
from absl import logging as absl_logging  # rliable's dependency, imported by the report

# Small tensors: one thread avoids two threads fighting over the CI machine's two cores.
torch.set_num_threads(1)

# absl's handler binds sys.stderr when absl is imported and, on close, closes that stream unless
# it is the current sys.stderr. Hydra's logging set-up closes every handler, so a recipe run
# in-process under capsys, after a test that imported rliable, closed pytest's own capture file
# and every later test of the process failed. The interpreter's stderr is never closed.
absl_logging.get_absl_handler().python_handler.stream = sys.__stderr__


@pytest.fixture(scope="session")
def halfcheetah_5k(tmp_path_factory):
    """A 5,000-step random HalfCheetah-v5 dataset written in D4RL's format."""
    from torchrl_maple.data import collect_dataset

    path = tmp_path_factory.mktemp("data") / "halfcheetah-random-5k.hdf5"
    dataset = collect_dataset("HalfCheetah-v5", 5000, seed=0, path=path, progress=False)
    return path, dataset


@pytest.fixture(autouse=True)
def _drop_handlers_of_closed_streams():
    """After each test, remove log handlers whose stream the test's capture closed (hydra's job
    logging, run in this process by a recipe test, binds its console handler to the captured
    stream; a later test's log line would then fail on the closed file)."""
    yield
    loggers = [logging.getLogger(), *logging.Logger.manager.loggerDict.values()]
    for logger in loggers:
        for handler in list(getattr(logger, "handlers", [])):
            if getattr(getattr(handler, "stream", None), "closed", False):
                logger.removeHandler(handler)
