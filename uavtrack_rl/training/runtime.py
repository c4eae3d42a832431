"""Process settings that change how fast a run goes, never what it computes.

``keep_freed_memory``: glibc's ``malloc`` hands blocks above its mmap threshold (128 KiB, then
adapting) to the kernel on every ``free`` and trims the heap top above 128 KiB, so the same few MiB
of temporaries that every batched op allocates (a ``(512 x 5, 8, 64)`` weight gather in ZD-RL's
update is 5 MiB; an env step at E = 4096 makes dozens of such tensors) are page-faulted in again
on every call: the kernel zeroes each 4 KiB page. Raising the mmap and trim thresholds keeps the
freed memory in the heap for the next call. ``python benchmarks/train_throughput.py`` and
``benchmarks/env_throughput.py`` time both settings (``--no-malloc-tuning``). PyTorch's CPU
allocator is glibc's ``malloc``, so this is where it is tuned; no library here does it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["keep_freed_memory", "MMAP_THRESHOLD", "TRIM_THRESHOLD", "TOP_PAD"]

# mallopt parameter numbers (glibc malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
MMAP_THRESHOLD = 32 << 20  # glibc's largest allowed value (HEAP_MAX_SIZE / 2 on 64-bit)
TRIM_THRESHOLD = 1 << 30  # keep up to 1 GiB of freed heap for reuse
TOP_PAD = 64 << 20  # grow the heap 64 MiB at a time

_applied = False


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (once; idempotent).

    Returns True when the settings are in force, False where the C library is not glibc (macOS,
    musl, Windows), where this is a no-op. Results are unchanged: only where freed memory goes.
    """
    global _applied
    if _applied:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = all(
        mallopt(param, value) == 1
        for param, value in ((_M_MMAP_THRESHOLD, MMAP_THRESHOLD), (_M_TRIM_THRESHOLD, TRIM_THRESHOLD),
                             (_M_TOP_PAD, TOP_PAD))
    )
    _applied = ok
    return ok
