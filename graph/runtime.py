"""Process-wide memory settings made once when a command starts.

Why
---
A node on a large picture allocates and frees many arrays of several megabytes, and the studio
keeps recent results in memory, so new arrays keep arriving while old ones are let go. By
default glibc serves such sizes from fresh ``mmap`` regions or from a heap whose free top it
hands back to the system, and numpy asks for transparent huge pages on every large array. On
a virtual machine that returns freed guest memory to its host (free page reporting works on
2 MiB blocks: exactly what freed huge pages are), a page the process has not touched lately
then costs a fault into the host on its first touch, and a node that reuses memory pays that
again and again. Keeping freed memory in the process avoids it.

What
----
:func:`keep_freed_memory`

- sets glibc's ``M_MMAP_THRESHOLD`` to its largest value (32 MiB) and ``M_TRIM_THRESHOLD`` to
  2 GiB: blocks up to 32 MiB come from the heap, and a freed block stays with the process for
  the next array instead of going back to the system (the process keeps its peak footprint
  until it ends, which a command can afford; the studio's results are bounded by
  ``--memory-mb`` anyway);
- turns off numpy's huge-page advice for its large arrays (``NUMPY_MADVISE_HUGEPAGE=0``), so
  that freed memory is not handed back in the 2 MiB blocks the host takes.

``RELIEF_KEEP_MEMORY=0`` in the environment leaves the defaults. With another C library than
glibc (musl, macOS) only numpy's advice is changed.
"""

from __future__ import annotations

import ctypes
import os
import sys

#: glibc's ``mallopt`` parameter numbers (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: The largest mmap threshold glibc accepts on 64-bit systems (32 MiB).
MMAP_THRESHOLD = 32 << 20
#: Free heap space kept before trimming (2 GiB - 1, the largest int).
TRIM_THRESHOLD = (1 << 31) - 1

_applied: bool | None = None


def _no_huge_pages() -> None:
    if "numpy" not in sys.modules:
        os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")  # read when numpy is imported
        return
    try:  # numpy is loaded already: the same switch, through numpy's own setter
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # numpy < 2
        try:
            from numpy.core.multiarray import _set_madvise_hugepage
        except ImportError:
            return
    _set_madvise_hugepage(False)


def keep_freed_memory() -> bool:
    """Keep freed memory in the process and large arrays on small pages (module docstring);
    True when glibc took the settings. Idempotent; call it before the heavy work starts."""
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if os.environ.get("RELIEF_KEEP_MEMORY", "1") == "0":
        return False
    _no_huge_pages()
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # glibc only: musl's mallopt does nothing
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    _applied = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
                    and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _applied
