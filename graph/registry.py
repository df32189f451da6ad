"""The registry: node declarations and file writers, gathered from a plugin package.

The engine knows no node by name. ``Registry.from_package("nodes")`` imports every module of
that package, which declares its nodes with :func:`graph.node.declare` and its writers with
:func:`writer`; the registry then holds them.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import Callable

from .errors import UnknownNodeTypeError, did_you_mean
from .node import NodeSpec, declared


@dataclass(frozen=True)
class Writer:
    """Writes a value of ``type`` to a file with extension ``ext``.

    ``func(path, value, meta)`` writes to ``path`` (a temporary name: the engine moves it into
    place); ``meta`` is a dict of text metadata to embed where the format allows.
    """

    type: str
    ext: str
    func: Callable
    doc: str = ""


_WRITERS: list[Writer] = []


def writer(type: str, *exts: str, doc: str = ""):
    """Decorator registering a file writer for a port type and one or more extensions."""

    def wrap(func):
        for ext in exts:
            _WRITERS.append(Writer(type, ext.lower().lstrip("."), func, doc))
        return func

    return wrap


_BEFORE_COMPUTE: list[Callable] = []


def before_compute(func):
    """Register ``func(plan, steps)``, called by :func:`graph.execute.execute` once a run,
    before its first step that computes (``steps``: that step and the ones after it), so that
    a node package can prepare what they need (the nodes' compiled kernels, say)."""
    _BEFORE_COMPUTE.append(func)
    return func


def before_compute_hooks() -> list[Callable]:
    """The functions registered with :func:`before_compute`."""
    return list(_BEFORE_COMPUTE)


class Registry:
    def __init__(self, specs: list[NodeSpec], writers: list[Writer]):
        self.specs: dict[str, NodeSpec] = {}
        for s in specs:
            if s.type in self.specs:
                raise ValueError(f"node type {s.type!r} is declared twice")
            self.specs[s.type] = s
        self.writers: dict[tuple[str, str], Writer] = {(w.type, w.ext): w for w in writers}

    @classmethod
    def from_package(cls, package: str = "nodes") -> "Registry":
        pkg = importlib.import_module(package)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg.__name__ + "."):
            importlib.import_module(info.name)
        mine = [s for s in declared() if s.module == package or s.module.startswith(package + ".")]
        return cls(mine, list(_WRITERS))

    def get(self, type_name: str) -> NodeSpec:
        try:
            return self.specs[type_name]
        except KeyError:
            raise UnknownNodeTypeError(
                f"unknown node type '{type_name}'" + did_you_mean(type_name, self.specs)
            ) from None

    def writer_for(self, type_name: str, ext: str) -> Writer | None:
        return self.writers.get((type_name, ext.lower().lstrip(".")))

    def extensions(self, type_name: str) -> list[str]:
        return sorted(e for (t, e) in self.writers if t == type_name)

    def describe(self) -> dict:
        return {name: spec.describe() for name, spec in sorted(self.specs.items())}


_DEFAULT: Registry | None = None


def default_registry() -> Registry:
    """The registry of the ``nodes`` package, built once per process."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = Registry.from_package("nodes")
    return _DEFAULT
