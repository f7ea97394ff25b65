"""Large temporaries recycled by the C heap instead of mapped afresh each time.

glibc's malloc serves a block above its mmap threshold (dynamic, at most 32 MB by default) by a fresh
``mmap`` and returns it with ``munmap`` when freed, so every page of every such temporary faults on first
touch. An iterative solver that allocates the same 75 MB arrays a few dozen times a step (numpy and
scipy.fft have no output buffers for most of their operations) then spends a large part of its time in
the kernel zeroing pages. Inside :func:`reused_large_blocks` such blocks come from the heap and stay there
between steps; on leaving, the thresholds are set where glibc's dynamic threshold settles after large
frees (32 MB, trimming above 64 MB) and the free memory is returned to the system (``malloc_trim``).
Elsewhere than glibc (macOS, Windows, musl) it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache

__all__ = ["reused_large_blocks"]

_M_TRIM_THRESHOLD = -1  # mallopt parameters (malloc.h)
_M_MMAP_THRESHOLD = -3
# afterwards: where glibc's dynamic threshold settles once large blocks have been freed (its maximum, and
# twice that for trimming); an explicit setting switches the dynamic adjustment off for good
_AFTER_MMAP = 32 * 1024 * 1024
_AFTER_TRIM = 2 * _AFTER_MMAP


@lru_cache(maxsize=1)
def _glibc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # noqa: B018 - present in glibc only
    except (OSError, AttributeError):
        return None
    return libc


@contextmanager
def reused_large_blocks(max_block_bytes: int = 1 << 30) -> Iterator[None]:
    """Blocks up to ``max_block_bytes`` come from the heap and are kept for reuse while inside; glibc's
    settled thresholds and a trimmed heap afterwards. A no-op where the C library is not glibc or refuses."""
    libc = _glibc()
    if libc is None or not libc.mallopt(_M_MMAP_THRESHOLD, int(max_block_bytes)):
        yield
        return
    libc.mallopt(_M_TRIM_THRESHOLD, int(2 * max_block_bytes))
    try:
        yield
    finally:
        libc.mallopt(_M_MMAP_THRESHOLD, _AFTER_MMAP)
        libc.mallopt(_M_TRIM_THRESHOLD, _AFTER_TRIM)
        libc.malloc_trim(0)
