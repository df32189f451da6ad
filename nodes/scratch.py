"""Work buffers kept between calls of a node's function in one process.

Why
---
The bilateral filter needs about 150 MB of work buffers at 1024 px (the powers of the normals,
the rounds of blurred channels, the pieces' own normals). glibc serves a block over 32 MiB
from a fresh ``mmap`` every time (graph/runtime.py: that is its largest threshold), and a block
made by a thread other than the main one from a heap of that thread's own, which glibc hands
back to the system when it empties. Either way every call touches new pages, and the studio
runs its nodes in a worker thread, so each change upstream of a filter would fault its buffers
in again; where a page first touched costs a fault into the host (a virtual machine), that is
a large part of the filter's time.

What
----
:class:`WorkBuffers` lends flat arrays and takes them back: a buffer given back is lent again
to the next call that needs at most its size, so a long-lived process keeps touching the same
pages. What it holds while nobody uses it is bounded (``limit`` bytes; the largest buffers
are dropped first beyond that). The contents of a lent buffer are arbitrary, as with
``np.empty``. Buffers are lent to one caller at a time (thread-safe), so two filters running
at once each get their own.
"""

from __future__ import annotations

import threading

import numpy as np


class WorkBuffers:
    """A pool of flat work arrays, ``limit`` bytes at most held while unused."""

    def __init__(self, limit: int = 512 << 20):
        self.limit = limit
        self._free: list[np.ndarray] = []  # flat uint8 arrays, by size
        self._lock = threading.Lock()
        self.made = 0  # bytes of the buffers made so far (the rest was lent again)

    def held(self) -> int:
        """Bytes held while unused."""
        with self._lock:
            return sum(b.nbytes for b in self._free)

    def take(self, shape, dtype, lent: list) -> np.ndarray:
        """An uninitialised array of ``shape`` and ``dtype``; its buffer is appended to
        ``lent`` (give it back with :meth:`give`)."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        dtype = np.dtype(dtype)
        n = dtype.itemsize * int(np.prod(shape, dtype=np.int64))
        buf = None
        with self._lock:
            # the smallest that fits (the list is kept sorted by size)
            i = next((i for i, b in enumerate(self._free) if b.nbytes >= n), None)
            if i is not None:
                buf = self._free.pop(i)
        if buf is None:
            buf = np.empty(max(n, 1), np.uint8)
            with self._lock:
                self.made += buf.nbytes
        lent.append(buf)
        return buf[:n].view(dtype).reshape(shape)

    def give(self, lent: list) -> None:
        """Take back the buffers of ``lent`` (the arrays made from them must no longer be
        used); ``lent`` is emptied."""
        with self._lock:
            self._free.extend(lent)
            self._free.sort(key=lambda b: b.nbytes)
            total = sum(b.nbytes for b in self._free)
            while self._free and total > self.limit:
                total -= self._free.pop().nbytes
        lent.clear()

    def clear(self) -> None:
        """Let every unused buffer go."""
        with self._lock:
            self._free.clear()


#: The process's pool for the filters (nodes/bilateral/).
BUFFERS = WorkBuffers()
