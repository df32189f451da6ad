"""Execution: run the plan's steps in order, each result keyed, reused from the store when
its key is there, otherwise computed and stored.

A step's key depends on its node type, implementation version and code, resolved params,
input files' bytes and the keys of its inputs (:func:`graph.cache.keys.node_key`), so a result
computed by any recipe is found again by any other with the same upstream work. The store is
any :class:`~graph.cache.base.Store`.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .cache.base import Store
from .cache.keys import canonical_json, node_key
from .context import Cancelled, Context
from .errors import InputDataError, UserError
from .plan import Plan, Step
from .registry import before_compute_hooks
from .types import ANY, TYPES, freeze


class _Values(Mapping):
    """One step's output values ``{port: value}``, read from the store on first use (a
    cached step whose values nothing asks for is never read)."""

    def __init__(self, ports, load):
        self._ports, self._load, self._values = ports, load, None

    def _get(self) -> dict:
        if self._values is None:
            self._values = self._load()
        return self._values

    def __getitem__(self, port):
        return self._get()[port]

    def __iter__(self):
        return iter(self._ports)

    def __len__(self):
        return len(self._ports)


class _Outputs(dict):
    """``Execution.outputs``: a cached step's values are read when first looked up."""

    def __getitem__(self, k):
        v = super().__getitem__(k)
        return v[k[1]] if isinstance(v, _Values) else v

    def get(self, k, default=None):
        return self[k] if k in self else default

    def items(self):
        return [(k, self[k]) for k in self]

    def values(self):
        return [self[k] for k in self]


@dataclass
class NodeResult:
    id: str
    type: str
    status: str  # computed | cached | skipped (a node that failed: skipped, with failed=True)
    seconds: float = 0.0
    key: str | None = None
    failed: bool = False
    results: dict = field(default_factory=dict)  # small JSON summaries of outputs, by port


@dataclass
class Execution:
    results: dict[str, NodeResult] = field(default_factory=dict)
    outputs: dict[tuple[str, str], object] = field(default_factory=_Outputs)  # for writers
    keys: dict[str, str] = field(default_factory=dict)
    files_read: dict[str, list] = field(default_factory=dict)  # node id -> side files read


class NodeFailed(Exception):
    """An internal fault inside a node's function (not a user error)."""

    def __init__(self, node: str, original: BaseException):
        super().__init__(f"node '{node}' failed: {type(original).__name__}: {original}")
        self.node = node
        self.original = original


def _check_sizes(step: Step, inputs: dict):
    sizes = {}
    for port, value in inputs.items():
        decl = step.spec.input(port)
        if value is None:
            continue
        if decl.type == ANY:
            if isinstance(value, np.ndarray) and value.ndim >= 2:
                sizes[port] = tuple(value.shape[:2])
        elif TYPES[decl.type].is_map:
            sizes[port] = TYPES[decl.type].size(value)
    if len(set(sizes.values())) > 1:
        text = ", ".join(f"{p} is {w}x{h}" for p, (h, w) in sizes.items())
        raise InputDataError(f"inputs of different sizes meet here ({text}, width x height)",
                             field="in")


def _normalise_outputs(step: Step, result) -> dict:
    names = [p.name for p in step.spec.outputs]
    if isinstance(result, dict):
        missing = [n for n in names if n not in result]
        if missing:
            raise TypeError(f"returned no value for output(s) {', '.join(missing)}")
        values = {n: result[n] for n in names}
    elif isinstance(result, tuple) and len(names) > 1:
        if len(result) != len(names):
            raise TypeError(f"returned {len(result)} values for {len(names)} outputs")
        values = dict(zip(names, result))
    elif len(names) == 1:
        values = {names[0]: result}
    else:
        raise TypeError(f"must return a dict of its outputs {', '.join(names)}")
    out = {}
    for port in step.spec.outputs:
        try:
            out[port.name] = freeze(TYPES[port.type].coerce(values[port.name]))
        except TypeError as exc:
            raise TypeError(f"output '{port.name}': {exc}") from None
    return out


def _summaries(ports: dict, values: dict) -> dict:
    """The small JSON summaries that output types offer for the report (e.g. tables)."""
    out = {}
    for port, ptype in ports.items():
        summarise = TYPES[ptype].report
        if summarise is not None:
            summary = summarise(values[port])
            if summary is not None:
                out[port] = summary
    return out


def run_step(step: Step, inputs: dict, ctx: Context) -> dict:
    """Call one node's function on its inputs and params; returns checked, read-only outputs."""
    if step.spec.same_size:
        _check_sizes(step, inputs)
    kwargs = {p.name: inputs.get(p.name) for p in step.spec.inputs}
    for decl in step.spec.params:
        kwargs[decl.pyname] = step.params[decl.name]
    kwargs["ctx"] = ctx
    result = step.spec.func(**kwargs)
    return _normalise_outputs(step, result)


def _over_limit(store: Store, key: str, ports: dict, max_pixels: int) -> bool:
    """Whether the store holds, for ``key``, a map of more than ``max_pixels`` pixels (read
    from the entry's headers, without loading it)."""
    return any(h * w > max_pixels for h, w in store.map_sizes(key, ports))


def side_key(key0: str, files: list) -> str | None:
    """The effective key of a node that read side files: its key with the name and sha256 of
    every side file; None when one of them can no longer be read (the node recomputes)."""
    import hashlib

    from .cache.keys import file_digest

    try:
        parts = sorted((f["name"], file_digest(f["path"])) for f in files)
    except (OSError, KeyError, TypeError):
        return None
    doc = canonical_json({"key": key0, "side_files": parts})
    return hashlib.sha256(doc.encode()).hexdigest()


def execute(plan: Plan, store: Store, ctx: Context, *,
            on_start: Callable[[Step], None] | None = None,
            on_done: Callable[[Step, NodeResult, dict], None] | None = None) -> Execution:
    """Run ``plan``; values needed by the plan's outputs are kept in ``Execution.outputs``.

    ``on_done(step, result, values)`` sees every step's output values as soon as they exist:
    ``values`` is a mapping, and a cached step's values are read from the store (and checked)
    only when something looks one up (a step that computes, an output written, the caller).
    Intermediate values are released as soon as their last consumer has run.
    """
    ex = Execution()
    for nid in plan.skipped:
        ex.results[nid] = NodeResult(nid, plan.recipe.nodes[nid].type, "skipped")
    wanted = {(o.source.node, o.source.port) for o in plan.outputs}
    consumers: Counter = Counter()
    for step in plan.steps:
        for src in step.inputs.values():
            consumers[(src.node, src.port)] += 1
    live: dict[tuple[str, str], object] = {}
    file = plan.recipe.file
    steps = {step.id: step for step in plan.steps}

    def compute(step: Step, inputs: dict):
        try:
            node_ctx = ctx.for_node(step.id)
            return run_step(step, inputs, node_ctx), node_ctx
        except UserError as exc:
            exc.field = step.spec.qualify(exc.field)
            exc.located(file=file, node=step.id)
            raise
        except (KeyboardInterrupt, Cancelled):
            raise
        except MemoryError as exc:
            raise InputDataError(f"not enough memory ({exc}); are the sizes or params "
                                 "much larger than intended?", file=file,
                                 node=step.id) from None
        except Exception as exc:  # noqa: BLE001 - an internal fault, reported with its node
            raise NodeFailed(step.id, exc) from exc

    def deferred(step: Step, key: str, ports: dict) -> _Values:
        def load():
            values = store.get(key, ports)
            if values is None:  # damaged (get warned and removed it) or gone: recompute
                t0 = time.perf_counter()
                inputs = {port: value_of(src.node)[src.port]
                          for port, src in step.inputs.items()}
                values, _ = compute(step, inputs)
                store.put(key, ports, values)
                res = ex.results[step.id]
                res.status, res.failed = "computed", False
                res.seconds += time.perf_counter() - t0
            return values
        return _Values(ports, load)

    lazy: dict[str, _Values] = {}

    def value_of(nid: str) -> _Values:
        if nid not in lazy:  # a computed step whose values were released: from the store
            st = steps[nid]
            lazy[nid] = deferred(st, ex.keys[nid], {p.name: p.type for p in st.spec.outputs})
        return lazy[nid]

    def hit(key: str, ports: dict):
        """The entry's values (a :class:`_Values` when the store can tell a hit unread)."""
        if _over_limit(store, key, ports, ctx.max_pixels):
            return None
        if store.has(key, ports):  # a hit told without reading it
            return deferred(step, key, ports)
        return store.get(key, ports)  # absent, or damaged: get() repairs it

    first_compute = True  # the before_compute hooks run before it (graph/registry.py)
    for step in plan.steps:
        ctx.check_cancelled()  # between nodes: a cancelled run stops before the next one
        input_keys = {port: f"{ex.keys[src.node]}/{src.port}" for port, src in
                      step.inputs.items()}
        result = NodeResult(step.id, step.spec.type, "skipped", failed=True)
        ex.results[step.id] = result
        t0 = time.perf_counter()
        try:
            key = node_key(step.spec, step.params, input_keys,
                           code=store.code_fingerprint(step.spec.func))
        except OSError as exc:
            raise UserError(f"cannot read an input file: {exc}", file=file, node=step.id) from None
        result.key = key
        ex.keys[step.id] = key
        ports = {p.name: p.type for p in step.spec.outputs}
        if on_start:
            on_start(step)
        # a cached map larger than this run's --max-pixels is not handed out: the node runs
        # and refuses it as it would without the cache
        values = hit(key, ports)
        key0 = key
        if values is None:  # a loader that read side files keeps its entry under a side key
            files = store.get_side_files(key0)
            side = side_key(key0, files) if files else None
            if side is not None:
                key = result.key = ex.keys[step.id] = side
                values = hit(key, ports)
                if values is not None:
                    ex.files_read[step.id] = files
        if values is not None:
            result.status, result.failed = "cached", False
            if isinstance(values, _Values):
                lazy[step.id] = values
        else:
            inputs = {}
            for port, src in step.inputs.items():
                value = live[(src.node, src.port)]
                inputs[port] = value[src.port] if isinstance(value, _Values) else value
            if first_compute:
                first_compute = False
                for prepare_compute in before_compute_hooks():
                    prepare_compute(plan, plan.steps[plan.steps.index(step):])
            values, node_ctx = compute(step, inputs)
            result.failed = False
            if node_ctx.files_read:
                files = list(node_ctx.files_read)
                ex.files_read[step.id] = files
                key = result.key = ex.keys[step.id] = side_key(key0, files) or key0
                store.put_side_files(key0, files)
            else:
                key = result.key = ex.keys[step.id] = key0
            store.put(key, ports, values)
            result.status = "computed"
        result.seconds = time.perf_counter() - t0
        result.results = _summaries(ports, values)
        if on_done:
            on_done(step, result, values)
        for port in ports:
            # a cached step's entry stands in for its values until one is looked up
            value = values if isinstance(values, _Values) else values[port]
            if consumers[(step.id, port)] or (step.id, port) in wanted:
                live[(step.id, port)] = value
            if (step.id, port) in wanted:
                ex.outputs[(step.id, port)] = value
        for src in step.inputs.values():
            consumers[(src.node, src.port)] -= 1
            if consumers[(src.node, src.port)] <= 0 and (src.node, src.port) not in wanted:
                live.pop((src.node, src.port), None)
    return ex
