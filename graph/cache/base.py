"""What every store of node results offers: the abstract :class:`Store`.

The engine reads and writes results only through this interface (graph/execute.py runs a
plan against a store; graph/runner.py and graph/live.py hand one to it), so any object that
subclasses :class:`Store` can hold the results: the disk cache, no cache, a memory layer, a
layer that waits for entries other processes are computing, or a test's fake. A store must
``get`` and ``put`` entries; every other method has a default that suits a store which can do
no more than that, and a store overrides only what it can do better (as Hamilton's
``ResultStore`` leaves its optional methods to the stores that have them).

An entry is the output values ``{port: value}`` of one node under one key
(:func:`graph.cache.keys.node_key`); ``ports`` maps each port to its type name, so that a
store can write and rebuild values of any registered type (graph/types.py).
"""

from __future__ import annotations

import abc
import pathlib

from . import keys


class Store(abc.ABC):
    """Where node results are kept, by key. ``get`` and ``put`` are required; the rest have
    defaults (documented on each) that the engine relies on."""

    #: Whether results are kept at all (False for ``--no-cache``).
    enabled: bool = True
    #: The folder the entries are kept in (None: not on disk).
    root: pathlib.Path | None = None

    @abc.abstractmethod
    def get(self, key: str, ports: dict[str, str]) -> dict | None:
        """The values ``{port: value}`` of entry ``key``, or None when it is absent (or
        damaged: the store says so and forgets it, and the engine computes the node)."""

    @abc.abstractmethod
    def put(self, key: str, ports: dict[str, str], values: dict) -> None:
        """Keep ``values`` under ``key`` (a failure to keep them is the store's to report;
        the run goes on)."""

    def has(self, key: str, ports: dict[str, str]) -> bool:
        """Whether entry ``key`` is there for ``ports``, told without reading its values
        (then they are read only when something uses them). Default False: "cannot tell",
        and the engine calls :meth:`get` instead."""
        return False

    def map_sizes(self, key: str, ports: dict[str, str]) -> list[tuple[int, int]]:
        """(height, width) of every map entry ``key`` holds for ``ports``, without reading
        it, so that a cached map larger than a run's ``--max-pixels`` is not handed out.
        Default: none known (every entry is handed out)."""
        return []

    def get_side_files(self, key: str) -> list | None:
        """The files ``[{"path", "name"}]`` that the node of key ``key`` read besides its path
        params when it last computed (a loader's side files), or None. Default: None (such a
        node is computed again)."""
        return None

    def put_side_files(self, key: str, files: list) -> None:
        """Record the side files of the node of key ``key``. Default: not recorded."""

    def code_fingerprint(self, func) -> str:
        """The code fingerprint of a node's (or a writer's) function, part of its key.
        Default: :func:`graph.cache.keys.code_fingerprint` (a store may remember them)."""
        return keys.code_fingerprint(func)

    def memory(self) -> dict:
        """What the store holds in memory: ``{"bytes", "hits", "misses"}`` (the studio's
        status shows it). Default: nothing held, all zero."""
        return {"bytes": 0, "hits": 0, "misses": 0}

    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every entry put is kept for good; False if ``timeout`` passed first.
        Default: True (nothing waits)."""
        return True

    def pause_writes(self) -> None:
        """Hold back writes that may wait (a burst of work is under way) until
        :meth:`resume_writes`. Default: nothing to hold back."""

    def resume_writes(self, delay: float = 0.0) -> None:
        """End one :meth:`pause_writes`; waiting writes may start ``delay`` seconds later.
        Default: nothing to resume."""
