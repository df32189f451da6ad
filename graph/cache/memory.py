"""A resident in-memory layer over a store: the session's recent results, bounded in bytes.

:class:`MemoryStore` wraps any store (a :class:`~graph.cache.store.DiskStore`, or a
:class:`~graph.cache.store.NullStore`) with the same ``get``/``put``. A hit in memory costs a
dictionary look-up; a miss falls through to the wrapped store, and what it finds is kept in
memory too. Every ``put`` goes to the wrapped store as well, so a long-lived process and
``relief run`` share results both ways under the same keys. The values are the engine's
read-only arrays, handed out as they are (no copy). The least recently used entries are
dropped once the held bytes pass ``max_bytes``; an entry larger than the budget is not held.

With ``write_behind=True`` a ``put`` returns once the values are held in memory, and one
background thread writes them to the wrapped store in order (writing a large map to a busy
disk takes longer than a live preview should wait). At most ``max_bytes / 2`` wait to be
written; past that, ``put`` writes itself. ``flush()`` waits until everything is written;
``close()`` flushes and stops the thread.

A live session computes in bursts: a slider passes through many values, each giving new
results, and writing them all competes with the computing of the next ones. So a writer may
be told to wait: between ``pause_writes()`` and ``resume_writes(delay)`` (and ``delay``
seconds after it) nothing is written, except by ``flush()``. While writes wait and the queue
is full, a new result pushes out the OLDEST unwritten ones (counted in ``dropped``): in a
burst those are the values passed through, and the newest, those on screen, are written when
the burst ends. A dropped result is only a cache entry not made; it stays in memory while
memory has room, and is queued again when it is read from there (a slider brought back to an
earlier value).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict

from ..types import TYPES, Mesh
from .base import Store

DEFAULT_MEMORY_BYTES = 1 << 30  # 1 GiB: about 80 layers of a 1024 x 1024 normal map


def value_bytes(values: dict) -> int:
    """The bytes of the arrays (and texts) that hold ``{port: value}``."""
    total = 0
    for value in values.values():
        if isinstance(value, str):  # a program's text (ASCII: a byte a character)
            total += len(value)
            continue
        arrays = (value.vertices, value.faces) if isinstance(value, Mesh) else (value,)
        total += sum(int(getattr(a, "nbytes", 0)) for a in arrays)
    return total


class MemoryStore(Store):
    """The store ``inner`` with its recent entries held in memory (module docstring)."""

    def __init__(self, inner: Store, max_bytes: int = DEFAULT_MEMORY_BYTES, *,
                 write_behind: bool = False):
        if max_bytes < 0:
            raise ValueError("max_bytes must be >= 0")
        self.inner = inner
        self.max_bytes = int(max_bytes)
        self.write_behind = write_behind
        self.bytes = 0
        self.hits = 0
        self.misses = 0
        self._held: OrderedDict[str, tuple[dict, int]] = OrderedDict()
        self._lock = threading.Lock()
        self._written = threading.Condition(self._lock)
        self._pending: OrderedDict[str, tuple[dict, dict, int]] = OrderedDict()
        self._pending_bytes = 0
        self._writing: str | None = None
        self._writer: threading.Thread | None = None
        self._stop = False
        self._paused = 0  # pause_writes() not yet resumed
        self._quiet_from = 0.0  # monotonic time from which a resumed writer may write
        self._flushing = 0
        self.dropped = 0  # unwritten entries let go while writes waited (module docstring)
        self._unwritten: dict[str, dict] = {}  # of those, the ones still held: key -> ports

    @property
    def enabled(self):
        return self.inner.enabled

    @property
    def root(self):
        return self.inner.root

    def code_fingerprint(self, func) -> str:
        return self.inner.code_fingerprint(func)

    def __contains__(self, key: str) -> bool:
        with self._lock:
            return key in self._held

    def _hold(self, key: str, values: dict):
        size = value_bytes(values)
        if size > self.max_bytes:
            return
        with self._lock:
            old = self._held.pop(key, None)
            if old is not None:
                self.bytes -= old[1]
            self._held[key] = (values, size)
            self.bytes += size
            while self.bytes > self.max_bytes and self._held:
                gone, (_, dropped) = self._held.popitem(last=False)
                self.bytes -= dropped
                self._unwritten.pop(gone, None)

    def _resident(self, key: str, ports: dict[str, str]) -> dict | None:
        """The values of ``key`` held in memory or waiting to be written (dropped from memory
        but not yet written), if they have every port; called with the lock held."""
        entry = self._held.get(key)
        if entry is None and key in self._pending:
            entry = self._pending[key][1:]
        if entry is not None and all(p in entry[0] for p in ports):
            return entry[0]
        return None

    def get(self, key: str, ports: dict[str, str]):
        again = None
        with self._lock:
            values = self._resident(key, ports)
            if values is not None:
                if key in self._held:
                    self._held.move_to_end(key)
                self.hits += 1
                again = self._unwritten.pop(key, None)
        if values is not None:
            if again is not None:  # let go unwritten, and wanted again: queued anew
                self._queue(key, again, values)
            return {p: values[p] for p in ports}
        self.misses += 1
        values = self.inner.get(key, ports)
        if values is not None:
            self._hold(key, values)
        return values

    def map_sizes(self, key: str, ports: dict[str, str]) -> list[tuple[int, int]]:
        """The sizes of the maps held for ``key`` (from the arrays themselves), else the inner
        store's, so that a held map larger than a run's ``--max-pixels`` is not handed out
        either."""
        with self._lock:
            values = self._resident(key, ports)
        if values is None:
            return self.inner.map_sizes(key, ports)
        return [tuple(int(n) for n in values[p].shape[:2]) for p, ptype in ports.items()
                if TYPES[ptype].is_map]

    def memory(self) -> dict:
        return {"bytes": self.bytes, "hits": self.hits, "misses": self.misses}

    def get_side_files(self, key: str) -> list | None:
        return self.inner.get_side_files(key)

    def put_side_files(self, key: str, files: list) -> None:
        self.inner.put_side_files(key, files)

    def has(self, key: str, ports: dict[str, str]) -> bool:
        """Whether :meth:`get` would find ``key`` (the inner store's check, unread)."""
        with self._lock:
            if self._resident(key, ports) is not None:
                return True
        return bool(self.inner.has(key, ports))

    def put(self, key: str, ports: dict[str, str], values: dict):
        values = dict(values)
        if not self.write_behind:
            self.inner.put(key, ports, values)
            self._hold(key, values)
            return
        self._hold(key, values)
        self._queue(key, ports, values)

    def _queue(self, key, ports, values):
        """Queue one entry for the writer (or write it here when the queue is full and writes
        do not wait)."""
        size = value_bytes(values)
        with self._lock:
            self._unwritten.pop(key, None)
            if key in self._pending or key == self._writing:
                return
            budget = self.max_bytes // 2
            if self._waiting() and size <= budget:
                for older in list(self._pending):  # oldest first; not the one being written
                    if self._pending_bytes + size <= budget:
                        break
                    if older != self._writing:
                        gone_ports, _, gone_size = self._pending.pop(older)
                        self._pending_bytes -= gone_size
                        self.dropped += 1
                        if older in self._held:  # queued again if it is wanted again
                            self._unwritten[older] = gone_ports
            queued = self._pending_bytes + size <= budget and not self._stop
            if queued:
                self._pending[key] = (dict(ports), values, size)
                self._pending_bytes += size
                if self._writer is None:
                    self._writer = threading.Thread(target=self._write_loop,
                                                    name="relief-cache-writer", daemon=True)
                    self._writer.start()
                self._written.notify_all()
        if not queued:
            self.inner.put(key, ports, values)

    def _waiting(self) -> bool:
        """Whether writes wait now (paused or within the delay after a resume; not while a
        flush or close asks for them). Called with the lock held."""
        if self._flushing or self._stop:
            return False
        return bool(self._paused) or time.monotonic() < self._quiet_from

    def pause_writes(self):
        """Let nothing be written (but by :meth:`flush`) until :meth:`resume_writes`."""
        with self._lock:
            self._paused += 1

    def resume_writes(self, delay: float = 0.0):
        """End one :meth:`pause_writes`; writing starts ``delay`` seconds later (unless paused
        again meanwhile)."""
        with self._lock:
            self._paused = max(0, self._paused - 1)
            self._quiet_from = max(self._quiet_from, time.monotonic() + max(0.0, delay))
            self._written.notify_all()

    def _write_loop(self):
        while True:
            with self._lock:
                while True:
                    if not self._pending:
                        if self._stop:
                            return
                        self._written.wait()
                    elif self._waiting():
                        left = self._quiet_from - time.monotonic()
                        self._written.wait(left if not self._paused and left > 0 else None)
                    else:
                        break
                key, (ports, values, size) = next(iter(self._pending.items()))
                self._writing = key
            try:
                self.inner.put(key, ports, values)
            except Exception:  # noqa: BLE001 - a store reports its own failures; keep writing
                pass
            del values
            with self._lock:
                self._pending.pop(key, None)
                self._pending_bytes -= size
                self._writing = None
                self._written.notify_all()

    @property
    def pending(self) -> int:
        """Entries waiting to be written to the wrapped store."""
        with self._lock:
            return len(self._pending)

    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every entry is in the wrapped store (a pause does not hold it back);
        False if ``timeout`` passed first."""
        end = None if timeout is None else time.monotonic() + timeout
        with self._lock:
            self._flushing += 1
            self._written.notify_all()
            try:
                while self._pending or self._writing is not None:
                    left = None if end is None else end - time.monotonic()
                    if left is not None and left <= 0:
                        return False
                    self._written.wait(left)
            finally:
                self._flushing -= 1
        return True

    def close(self):
        self.flush()
        with self._lock:
            self._stop = True
            self._written.notify_all()
        if self._writer is not None:
            self._writer.join(timeout=10)

    def clear(self):
        with self._lock:
            self._held.clear()
            self.bytes = 0
