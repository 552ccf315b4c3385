"""Keep freed tensor memory in the process, so large CPU tensors do not page-fault at every step.

glibc's ``malloc`` serves any block above its mmap threshold (at most 32 MiB on 64-bit) with a
fresh ``mmap`` and gives it back to the kernel at ``free``; the next allocation of that size
then faults in and zeroes every page again. Training a 200-member ensemble (MAPLE-200, paper
Sec. 6.3.2) allocates activations of ``200 x 256 x 200`` float32 = 41 MB per layer and step, so
on the CPU those faults, not the products, set much of its pace: measured here on a 2-core AMD
EPYC, an elementwise op on such a tensor costs 40 ms fresh and 7 ms in reused memory
(``python bench/allocator.py`` compares whole training steps).

:func:`keep_freed_memory` turns that off for the process, as ``MALLOC_MMAP_MAX_=0`` and a large
``MALLOC_TRIM_THRESHOLD_`` would at start-up: every block comes from the heap, and freed memory
stays there for the next step. The numbers computed do not change; the process keeps its peak
memory until it exits. PyTorch's CPU docs recommend the same effect through jemalloc or
tcmalloc, which would need a system library; this needs none. The recipes call it (set
``TORCHRL_MAPLE_MALLOC=default`` to leave glibc as it is); a user composing the modules in a
script calls it once at the start. On other C libraries (macOS, Windows, musl) it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os

from torchrl_maple.errors import ConfigError

__all__ = ["ENV_SWITCH", "keep_freed_memory"]

ENV_SWITCH = "TORCHRL_MAPLE_MALLOC"
"""Set to ``default`` to keep glibc's own allocation policy (the slower reference path)."""

_M_TRIM_THRESHOLD = -1  # glibc <malloc.h>
_M_MMAP_MAX = -4
_TRIM_NEVER = 2**31 - 1  # mallopt takes an int: 2 GiB of free memory at the top before a trim


@functools.cache
def _glibc():
    """The process's glibc, or ``None`` on another C library."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # noqa: B018 -- only glibc has it
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        return libc
    except (OSError, AttributeError):
        return None


def keep_freed_memory() -> bool:
    """Serve every allocation from the heap and never trim it (glibc ``mallopt``).

    Returns ``True`` if the policy was set, ``False`` if this is not glibc or
    ``TORCHRL_MAPLE_MALLOC=default`` asks to leave it. Calling it again is harmless.
    """
    setting = os.environ.get(ENV_SWITCH, "keep").strip().lower()
    if setting not in ("keep", "default"):
        fix = f"unset {ENV_SWITCH} or set it to default"
        raise ConfigError(ENV_SWITCH, setting, "must be 'keep' or 'default'", fix)
    libc = _glibc()
    if setting == "default" or libc is None:
        return False
    return bool(libc.mallopt(_M_MMAP_MAX, 0)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_NEVER))
