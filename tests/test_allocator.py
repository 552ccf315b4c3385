"""keep_freed_memory: large tensors reuse freed memory instead of faulting fresh pages in."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from torchrl_maple.allocator import ENV_SWITCH, _glibc, keep_freed_memory
from torchrl_maple.errors import ConfigError

glibc_only = pytest.mark.skipif(_glibc() is None, reason="mallopt is glibc's")

# 20 allocations of a 64 MiB tensor (16,384 pages of 4 KiB each), written through and freed,
# after 10 that let the heap grow to its steady size (aligned requests split the first holes)
PROBE = """
import json, resource, torch
from torchrl_maple.allocator import keep_freed_memory
active = keep_freed_memory()
for _ in range(10):
    torch.empty(16 << 20).fill_(1.0)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    torch.empty(16 << 20).fill_(1.0)
faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
print(json.dumps({"active": active, "faults": faults}))
"""


def _probe(policy: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != ENV_SWITCH}
    if policy is not None:
        env[ENV_SWITCH] = policy
    done = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@glibc_only
def test_freed_memory_is_reused_without_page_faults():
    kept = _probe(None)  # the default: keep
    assert kept["active"] is True
    assert kept["faults"] < 2_000  # 20 x 16,384 pages if each allocation were fresh


@glibc_only
def test_default_policy_leaves_glibc_as_it_is():
    plain = _probe("default")
    assert plain["active"] is False
    assert plain["faults"] > 20 * 16_384 // 2  # glibc maps and unmaps every 64 MiB block


def test_bad_switch_value_names_the_variable(monkeypatch):
    monkeypatch.setenv(ENV_SWITCH, "sometimes")
    with pytest.raises(ConfigError, match=ENV_SWITCH) as err:
        keep_freed_memory()
    assert "default" in str(err.value)
