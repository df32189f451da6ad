"""In-flight markers: concurrent runs on one cache folder compute each entry once.

:class:`InflightStore` wraps a :class:`~graph.cache.store.DiskStore`. On a miss it claims the
key by creating ``<root>/inflight/<key>`` exclusively (``O_CREAT | O_EXCL``) and lets its
caller compute; ``put`` stores the entry, then removes the marker. A run that misses while
another holds the marker waits until the entry appears (and reads it) or the marker goes
(then claims it itself). A marker is stale, and taken over, when its owner's process is gone
(same host) or when its owner has not refreshed it for ``stale_after`` seconds (a heartbeat
thread refreshes the markers a process holds every ``heartbeat`` seconds), so a worker
killed in the middle of a node delays the others by at most that long.

The markers only avoid duplicate work: correctness never depends on them, because the store
itself is safe when two processes write one entry.
"""

from __future__ import annotations

import json
import os
import pathlib
import socket
import threading
import time
import uuid

from .base import Store

INFLIGHT = "inflight"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


class _Heartbeat:
    """One daemon thread per process that refreshes the modification time of held markers."""

    def __init__(self, every: float):
        self.every = every
        self.held: set[pathlib.Path] = set()
        self.lock = threading.Lock()
        self.thread: threading.Thread | None = None

    def add(self, path: pathlib.Path):
        with self.lock:
            self.held.add(path)
            if self.thread is None or not self.thread.is_alive():
                self.thread = threading.Thread(target=self._loop, name="relief-inflight",
                                               daemon=True)
                self.thread.start()

    def discard(self, path: pathlib.Path):
        with self.lock:
            self.held.discard(path)

    def _loop(self):
        while True:
            time.sleep(self.every)
            with self.lock:
                paths = list(self.held)
            for p in paths:
                try:
                    os.utime(p)
                except OSError:
                    pass


_HEARTBEATS: dict[float, _Heartbeat] = {}
_HB_LOCK = threading.Lock()


def _heartbeat(every: float) -> _Heartbeat:
    with _HB_LOCK:
        if every not in _HEARTBEATS:
            _HEARTBEATS[every] = _Heartbeat(every)
        return _HEARTBEATS[every]


class InflightStore(Store):
    """A store that waits for entries another process is computing instead of computing them
    again. ``waited`` counts the keys this store waited for; ``claims`` the keys it holds.
    Everything but ``get`` and ``put`` is the wrapped store's."""

    def __init__(self, inner: Store, *, poll: float = 0.05, stale_after: float = 20.0,
                 heartbeat: float = 2.0):
        self.inner = inner
        self.root = inner.root
        self.folder = pathlib.Path(inner.root) / INFLIGHT
        self.poll = poll
        self.stale_after = stale_after
        self.beat = _heartbeat(heartbeat)
        self.claims: set[str] = set()
        self.waited: list[str] = []
        self.host = socket.gethostname()

    def __getattr__(self, name):  # path_of, remove, entries_info ... of the wrapped store
        return getattr(self.inner, name)

    def marker(self, key: str) -> pathlib.Path:
        return self.folder / key

    # -- claiming --------------------------------------------------------------------------
    def _claim(self, key: str) -> bool:
        path = self.marker(key)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError:  # a file where the markers go, say: it never holds a claim
            return True  # no marker possible here: compute without one
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        except OSError:
            return True
        with os.fdopen(fd, "w") as fh:
            json.dump({"host": self.host, "pid": os.getpid(), "time": time.time()}, fh)
        self.claims.add(key)
        self.beat.add(path)
        return True

    def _stale(self, path: pathlib.Path) -> bool | None:
        """True: the owner is gone; False: it is alive; None: the marker has gone."""
        try:
            st = path.stat()
            owner = json.loads(path.read_text() or "{}")
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            owner = {}  # being written this instant, or damaged: judge by its age
            try:
                st = path.stat()
            except OSError:
                return None
        if owner.get("host") == self.host and isinstance(owner.get("pid"), int):
            if not _alive(owner["pid"]):
                return True
        return time.time() - st.st_mtime > self.stale_after

    def _take_over(self, path: pathlib.Path):
        trash = path.with_name(f".stale.{path.name}.{uuid.uuid4().hex[:8]}")
        try:
            os.rename(path, trash)
            os.unlink(trash)
        except OSError:
            pass

    def release(self, key: str):
        if key in self.claims:
            path = self.marker(key)
            self.beat.discard(path)
            try:
                path.unlink()
            except OSError:
                pass
            self.claims.discard(key)

    def release_all(self):
        for key in list(self.claims):
            self.release(key)

    # -- the store interface ---------------------------------------------------------------
    def get(self, key: str, ports: dict[str, str]):
        waited = False
        while True:
            values = self.inner.get(key, ports)
            if values is not None:
                if waited:
                    self.waited.append(key)
                return values
            if self._claim(key):
                # the owner may have stored the entry and gone between our miss and our claim
                values = self.inner.get(key, ports)
                if values is None:
                    return None  # ours to compute; put() releases the marker
                self.release(key)
                if waited:
                    self.waited.append(key)
                return values
            path = self.marker(key)
            while True:
                state = self._stale(path)
                if state is None:
                    break  # the owner finished (or gave up): look again
                if state:
                    self._take_over(path)
                    break
                waited = True
                time.sleep(self.poll)

    def put(self, key: str, ports: dict[str, str], values: dict):
        try:
            self.inner.put(key, ports, values)
        finally:
            self.release(key)

    def has(self, key: str, ports: dict[str, str]) -> bool:
        return self.inner.has(key, ports)

    def map_sizes(self, key: str, ports: dict[str, str]) -> list[tuple[int, int]]:
        return self.inner.map_sizes(key, ports)

    def get_side_files(self, key: str) -> list | None:
        return self.inner.get_side_files(key)

    def put_side_files(self, key: str, files: list) -> None:
        self.inner.put_side_files(key, files)

    def code_fingerprint(self, func) -> str:
        return self.inner.code_fingerprint(func)

    def flush(self, timeout: float | None = None) -> bool:
        return self.inner.flush(timeout)

    def pause_writes(self) -> None:
        self.inner.pause_writes()

    def resume_writes(self, delay: float = 0.0) -> None:
        self.inner.resume_writes(delay)
