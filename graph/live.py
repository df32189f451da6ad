"""A long-lived, in-process session over one recipe: change a param, get one node's result.

:class:`Session` keeps the recipe, the params changed so far and a store (normally a
:class:`~graph.cache.memory.MemoryStore` over the disk cache, so that results are shared with
``relief run`` both ways). Each accepted change is numbered (1, 2, ...) and re-plans at once:
a bad value is refused with the same :class:`~graph.errors.UserError` (and message) that
``relief run --set`` gives. A request for a node's result runs only that node and its
upstream nodes, on one worker thread:

- a change cancels the work in progress (the engine checks the cancel flag between nodes,
  and long nodes check it on every progress update through ``ctx``); the cancelled request is
  then run again with the newest params, so a burst of changes costs one run, not one each;
- requests for the same node wait on one run;
- results unchanged by a change are found in memory under their unchanged cache key.

Besides params, the session's recipe itself may change: :meth:`Session.restructure` replaces,
adds or removes node entries (a new node, an input wired to another output;
:meth:`Session.wire_reader` wires an input to a file reader). Like a param change it makes a
new validated recipe and a new plan (a refused structure changes nothing), is numbered and can
be undone; :attr:`Session.recipe` is the live recipe and :attr:`Session.file_recipe` the one
the file holds. :meth:`Session.snapshot` reads the recipe, plan and change number together;
:meth:`Session.save` writes the live recipe back to a file. Changes naming one gesture (a
slider drag) are one undo step; :meth:`Session.history` lists the steps.

Every plan is made by :func:`graph.plan.prepare`, and export runs the recipe's outputs exactly
as ``relief run`` does (same plan, same writers, same metadata), so the same params give the
same bytes.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import pathlib
import threading
import time
from collections import OrderedDict

import networkx as nx

from .cache.base import Store
from .context import Cancelled, Context
from .errors import OverrideError, UserError, did_you_mean
from .execute import NodeFailed, execute
from .files import atomic_path
from .params import Override, nesting, parse_set
from .plan import Plan, prepare
from .recipe import ID_RE, MAX_DEPTH, NodeEntry, Recipe, load_recipe
from .registry import Registry


@dataclasses.dataclass
class NodeState:
    """What the page shows for one node."""

    state: str = "idle"  # idle | queued | running | computed | cached | cancelled | failed
    seconds: float = 0.0
    done: int = 0
    total: int = 0
    change: int = 0  # the change the last result or error reflects
    error: dict | None = None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class NodeValues:
    """One node's output values under the params of change ``change`` (what
    :meth:`Session.request` gives)."""

    node: str
    change: int
    key: str
    values: dict  # port -> value (read-only)
    types: dict  # port -> type name


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """The live recipe, its plan (every node a step) and the number of the change they
    reflect, read together (:meth:`Session.snapshot`)."""

    change: int
    recipe: Recipe
    plan: Plan


@dataclasses.dataclass(frozen=True)
class Wired:
    """What :meth:`Session.wire_reader` did: the reader node's id, whether it was added (else
    an existing one was given the value), the reference the input had before (when added) and
    the change's number."""

    node: str
    added: bool
    change: int
    replaced: str | None = None


def error_info(exc: BaseException) -> dict:
    """A one-line error as the command line prints it, plus where it points."""
    if isinstance(exc, UserError):
        return {"error": str(exc), "kind": type(exc).__name__, "node": exc.node,
                "field": exc.field, "line": exc.line}
    if isinstance(exc, NodeFailed):
        return {"error": f"internal error: {exc}", "kind": "NodeFailed", "node": exc.node,
                "field": None, "line": None}
    return {"error": f"internal error: {type(exc).__name__}: {exc}", "kind": type(exc).__name__,
            "node": None, "field": None, "line": None}


#: Seconds the session must have been idle before results go to the disk cache: a slider's
#: next value usually comes sooner, and the preview's picture is made in the meantime.
WRITE_AFTER_IDLE = 0.5


class Session:
    """One recipe, live. Thread-safe: every public method may be called from any thread.

    ``presets``, ``sets``, ``preset_search`` and ``cwd`` mean what they mean to
    :func:`graph.plan.prepare` (``cwd`` is taken once, when the session starts)."""

    def __init__(self, recipe_path, registry: Registry, store: Store, *, presets=(), sets=(),
                 preset_search=None, max_pixels: int | None = None, cwd=None):
        self.registry = registry
        self.store = store
        self.presets = list(presets)
        self.preset_search = (None if preset_search is None
                              else [pathlib.Path(p) for p in preset_search])
        self.cwd = pathlib.Path(cwd) if cwd else pathlib.Path.cwd()
        self.max_pixels = max_pixels
        self.file_recipe = load_recipe(recipe_path)
        self.recipe = self.file_recipe  # the live recipe: the file's, with restructure()s
        self.base_sets = [parse_set(s) if isinstance(s, str) else s for s in sets]
        self.changes: OrderedDict[tuple[str, str], object] = OrderedDict()
        # ("param", node, param, before, after), ("nodes", entries before, entries after) or
        # ("group", [steps], label or None): one undo step each
        self.undo_stack: list[tuple] = []
        self.redo_stack: list[tuple] = []
        self._gesture = None  # the gesture the newest undo step belongs to
        self.change = 0
        self.warnings: list[str] = []
        self.nodes: dict[str, NodeState] = {nid: NodeState() for nid in self.recipe.nodes}
        self.version = 0  # grows with every status update (for the event stream)
        self._lock = threading.RLock()
        self.plan = self._plan(self.changes)
        self._pending: OrderedDict[str, list[tuple[int, cf.Future]]] = OrderedDict()
        self._jobs: list = []  # other work (export), run in order between previews
        self._running: tuple[str, threading.Event] | None = None
        self._wake = threading.Condition(self._lock)
        self._stop = False
        self._worker = threading.Thread(target=self._loop, name="relief-session", daemon=True)
        self._worker.start()

    # -- params --------------------------------------------------------------------------------
    def _overrides(self, changes) -> list[Override]:
        out = list(self.base_sets)
        for (nid, pname), value in changes.items():
            out.append(Override(nid, pname, value, f"{nid}.{pname}={_yaml_text(value)}"))
        return out

    def _plan(self, changes, recipe=None, *, outputs: bool = False) -> Plan:
        """The plan of ``recipe`` (default: the live one) under ``changes``: every node a
        step (a preview may show any node), or with ``outputs`` the recipe's outputs."""
        recipe = recipe or self.recipe
        if not outputs:
            recipe = dataclasses.replace(recipe, outputs={})
        return prepare(recipe, self.registry, presets=self.presets,
                       sets=self._overrides(changes), preset_search=self.preset_search,
                       cwd=self.cwd)

    def export_plan(self) -> Plan:
        """The plan of the live recipe's outputs under the changes so far: the plan
        ``relief run`` makes with the same params."""
        with self._lock:
            changes, recipe = OrderedDict(self.changes), self.recipe
        return self._plan(changes, recipe, outputs=True)

    def snapshot(self) -> Snapshot:
        """The live recipe, its plan and the change number, consistent with each other."""
        with self._lock:
            return Snapshot(self.change, self.recipe, self.plan)

    def value(self, nid: str, pname: str):
        return self.plan.step(nid).params[pname]

    def source(self, nid: str, pname: str) -> str:
        return self.plan.resolved.sources[nid][pname]

    def check_name(self, nid, pname, value=None):
        """The declaration of ``nid.pname``; unknown names are refused as ``--set`` refuses
        them."""
        file = self.recipe.file
        if nesting(value) > MAX_DEPTH:  # before anything walks it (a repr, a YAML dump)
            raise OverrideError(f"the value is nested more than {MAX_DEPTH} levels deep",
                                file=file, node=str(nid)[:40],
                                field=f"--set {str(nid)[:40]}.{str(pname)[:40]}")
        text = f"{str(nid)[:40]}.{str(pname)[:40]}={_yaml_text(value)[:40]}"
        if not isinstance(nid, str) or nid not in self.recipe.nodes:
            raise OverrideError(f"no node '{str(nid)[:40]}' in the recipe"
                                + did_you_mean(str(nid), self.recipe.nodes), file=file,
                                node=str(nid)[:40], field=f"--set {text}")
        spec = self.registry.get(self.recipe.nodes[nid].type)
        if not isinstance(pname, str) or spec.param(pname) is None:
            raise OverrideError(f"node type '{spec.type}' has no param '{str(pname)[:40]}'"
                                + did_you_mean(str(pname), [p.name for p in spec.params]),
                                file=file, node=nid, field=f"--set {nid}.{str(pname)[:40]}")
        return spec.param(pname)

    def set(self, nid: str, pname: str, value, *, record: bool = True,
            gesture: str | None = None) -> int:
        """Change one param; returns the change's number. Raises :class:`UserError` (nothing
        changes) when the value is refused. A relative path is read from the recipe's folder.

        Consecutive changes that name the same ``gesture`` (a slider drag, a preset) are one
        undo step: the step goes back to the value before the gesture's first change."""
        decl = self.check_name(nid, pname, value)
        if decl.kind == "path" and isinstance(value, str) and value:
            p = pathlib.Path(value).expanduser()
            value = str(p if p.is_absolute() else self.recipe.folder / p)
        with self._lock:
            before = self.value(nid, pname)
            changes = OrderedDict(self.changes)
            changes[(nid, pname)] = value
            try:
                plan = self._plan(changes)
            except UserError as exc:
                exc.located(node=nid, field=f"params.{pname}")
                raise
            self.changes = changes
            self.plan = plan
            self.change += 1
            if record:
                self._record(("param", nid, pname, before, self.value(nid, pname)), gesture)
            self._changed_now()
            return self.change

    def set_many(self, values: list, *, label: str | None = None) -> int | None:
        """Change several params ``[(node, param, value), ...]`` as one undo step (a preset);
        refused values raise :class:`UserError` after the accepted ones are taken back.
        Returns the last change's number (None when ``values`` is empty)."""
        with self._lock:
            gesture = f"\0many{self.change}"
            depth = len(self.undo_stack)
            n = None
            try:
                for nid, pname, value in values:
                    n = self.set(nid, pname, value, gesture=gesture)
            except UserError:
                if n is not None and len(self.undo_stack) > depth:
                    self._apply(self.undo_stack.pop(), forward=False)
                    self._gesture = None
                raise
            if n is not None and label and self.undo_stack[-1][0] == "group":
                self.undo_stack[-1] = ("group", self.undo_stack[-1][1], label)
            elif n is not None and label:
                self.undo_stack[-1] = ("group", [self.undo_stack[-1]], label)
            self._gesture = None
            return n

    def _record(self, item, gesture):
        """Push an undo step, or merge it into the open gesture's step."""
        top = self.undo_stack[-1] if self.undo_stack else None
        if gesture is not None and top is not None and self._gesture == gesture:
            if top[0] == "param" and item[0] == "param" and top[1:3] == item[1:3]:
                self.undo_stack[-1] = (*top[:4], item[4])
            elif top[0] == "group":
                last = top[1][-1]
                parts = list(top[1])
                if last[0] == "param" and last[1:3] == item[1:3]:
                    parts[-1] = (*last[:4], item[4])
                else:
                    parts.append(item)
                self.undo_stack[-1] = ("group", parts, top[2])
            else:
                self.undo_stack[-1] = ("group", [top, item], None)
        else:
            self.undo_stack.append(item)
        self._gesture = gesture
        self.redo_stack.clear()

    def history(self) -> dict:
        """The undo steps (oldest first) and the redo steps (next first), as short labels."""
        with self._lock:
            return {"done": [_label(i) for i in self.undo_stack],
                    "undone": [_label(i) for i in reversed(self.redo_stack)]}

    def goto(self, steps: int) -> int | None:
        """Undo or redo until ``steps`` undo steps are done (a step of :meth:`history`
        clicked); the last change's number, None if nothing was to do."""
        with self._lock:
            total = len(self.undo_stack) + len(self.redo_stack)
            if not (isinstance(steps, int) and 0 <= steps <= total):
                raise OverrideError(f"there is no step {str(steps)[:20]} in the history "
                                    f"(0 to {total})", field="steps")
            n = None
            while len(self.undo_stack) > steps:
                n = self.undo()
            while len(self.undo_stack) < steps:
                n = self.redo()
            return n

    def startup_sets(self) -> list[str]:
        """The ``--set`` values the session was started with (session values: see
        :meth:`changed_params`), as ``node.param=value``."""
        with self._lock:
            return [ov.text for ov in self.base_sets]

    def lineage(self, nid: str) -> str:
        """A digest of what node ``nid``'s result depends on in the live plan: its type,
        params and wiring and those of every node upstream. Two plans with the same lineage
        give the same result (unless an input file changed on disk)."""
        import hashlib

        with self._lock:
            plan = self.plan
        if nid not in plan.graph:
            return ""
        up = nx.ancestors(plan.graph, nid) | {nid}
        parts = [(s.id, s.spec.type, s.spec.version, repr(sorted(s.params.items())),
                  sorted((k, v.node, v.port) for k, v in s.inputs.items()))
                 for s in plan.steps if s.id in up]
        return hashlib.sha256(repr(parts).encode()).hexdigest()[:32]

    def changed_params(self, startup: bool = True) -> dict:
        """Every param that the session's ``--set`` overrides (unless not ``startup``) or
        changes set, with its current value as a recipe file holds it: ``{(node, param):
        value}``, a path inside the recipe's folder relative to that folder."""
        with self._lock:
            folder = self.recipe.folder
            changes = {}
            for ov in self.base_sets if startup else ():
                changes[(ov.node, ov.param)] = self.value(ov.node, ov.param)
            for key in self.changes:
                changes[key] = self.value(*key)
            for (nid, pname), v in list(changes.items()):
                decl = self.check_name(nid, pname)
                if decl.kind == "path" and v is not None:
                    p = pathlib.Path(v)
                    changes[(nid, pname)] = (p.relative_to(folder).as_posix()
                                             if p.is_relative_to(folder) else str(p))
            return changes

    def save(self, dest, edit, *, startup: bool = True) -> pathlib.Path:
        """Write the live recipe to the file ``dest`` (atomically) and read it back as the
        session's recipe (:meth:`reload`), with no change in between.

        ``edit(text, nodes, values)`` gives the new file's text from the recipe file's text,
        the live recipe's node entries and :meth:`changed_params` (studio/recipe_edit.py keeps
        every other byte of the file). Without ``startup`` the start-up ``--set`` values are
        not written and stay session values. Returns ``dest``."""
        with self._lock:
            values = self.changed_params(startup)
            text = self.recipe.path.read_text(encoding="utf-8")
            new = edit(text, self.recipe.nodes, values)
            with atomic_path(dest) as tmp:
                pathlib.Path(tmp).write_text(new, encoding="utf-8")
            kept = [] if startup else list(self.base_sets)
            self.reload(dest, keep_sets=kept)
        return dest

    def _changed_now(self):
        for state in self.nodes.values():
            if state.state in ("computed", "cached"):
                state.state = "stale"
        self._cancel_running()
        self._bump()

    def entry(self, nid: str) -> NodeEntry | None:
        """The live recipe's entry of node ``nid`` (None if there is no such node)."""
        return self.recipe.nodes.get(nid)

    def references(self, nid: str) -> list[str]:
        """Where the live recipe uses node ``nid``'s outputs: ``"<node>.in.<port>"`` for an
        input, ``"outputs.<name>"`` for an output."""
        out = []
        for other, entry in self.recipe.nodes.items():
            for port, ref in entry.inputs.items():
                if ref.split(".", 1)[0] == nid:
                    out.append(f"{other}.in.{port}")
        for name, o in self.recipe.outputs.items():
            if o.ref.split(".", 1)[0] == nid:
                out.append(f"outputs.{name}")
        return out

    def restructure(self, entries: dict, *, record: bool = True) -> int:
        """Replace node entries of the live recipe: ``entries`` maps a node id to its new
        :class:`~graph.recipe.NodeEntry` (a new id adds the node, placed just before the first
        node that reads it) or to None (the node is removed, with the session's changes to its
        params). The new recipe is validated and planned as a recipe file is; a refused one
        raises :class:`UserError` and nothing changes. Returns the change's number."""
        with self._lock:
            old = self.recipe.nodes
            before = {nid: old.get(nid) for nid in entries}
            nodes = _place(old, entries)
            recipe = dataclasses.replace(self.recipe, nodes=nodes)
            changes = OrderedDict((k, v) for k, v in self.changes.items() if k[0] in nodes)
            plan = self._plan(changes, recipe)
            self.recipe, self.changes, self.plan = recipe, changes, plan
            self._sync_states()
            self.change += 1
            if record:
                self._record(("nodes", before, dict(entries)), None)
            self._changed_now()
            return self.change

    def wire_reader(self, nid: str, port: str, reader: str, param: str, value, *,
                    reuse=None) -> Wired:
        """Make input ``port`` of node ``nid`` read through a node of type ``reader`` whose
        param ``param`` is ``value``, in one change (undone in one step).

        The ``reader`` node feeding the port already is given the value when the port is the
        only place it is used and ``reuse(params)`` (its current params; default: always)
        accepts it; otherwise a new ``reader`` node ``<nid>_<port>`` (``_2``, ``_3``, ... when
        taken) is added with ``{param: value}`` and the port is wired to it. A refused value
        or structure raises :class:`UserError` and changes nothing."""
        with self._lock:
            entry = self.entry(nid)
            if entry is None:
                raise OverrideError(f"no node '{str(nid)[:40]}' in the recipe"
                                    + did_you_mean(str(nid), self.recipe.nodes),
                                    file=self.recipe.file, field="node")
            ref = entry.inputs.get(port)
            up = ref.split(".", 1)[0] if ref else None
            if up is not None and self.entry(up).type == reader \
                    and self.references(up) == [f"{nid}.in.{port}"] \
                    and (reuse is None or reuse(self._params_of(up))):
                return Wired(up, False, self.set(up, param, value))
            new_id = _fresh_id(f"{nid}_{port}", self.recipe.nodes, reader)
            node = NodeEntry(id=new_id, type=reader, inputs={}, params={param: value})
            wired = dataclasses.replace(entry, inputs={**entry.inputs, port: new_id})
            change = self.restructure({new_id: node, nid: wired})
            return Wired(new_id, True, change, replaced=ref)

    def _params_of(self, nid: str) -> dict:
        return dict(self.plan.step(nid).params)

    def _sync_states(self):
        for nid in self.recipe.nodes:
            self.nodes.setdefault(nid, NodeState())
        for nid in [n for n in self.nodes if n not in self.recipe.nodes]:
            del self.nodes[nid]
        for nid in [n for n in self._pending if n not in self.recipe.nodes]:
            _gone(nid, self._pending.pop(nid), self.recipe.file)

    def _apply(self, item, forward: bool) -> int:
        if item[0] == "group":
            n = None
            for part in (item[1] if forward else reversed(item[1])):
                n = self._apply(part, forward)
            return n
        if item[0] == "nodes":
            _, before, after = item
            return self.restructure(after if forward else before, record=False)
        _, nid, pname, before, after = item
        return self.set(nid, pname, after if forward else before, record=False)

    def undo(self) -> int | None:
        with self._lock:
            if not self.undo_stack:
                return None
            item = self.undo_stack[-1]
            self._gesture = None
            n = self._apply(item, forward=False)
            self.undo_stack.pop()
            self.redo_stack.append(item)
            return n

    def redo(self) -> int | None:
        with self._lock:
            if not self.redo_stack:
                return None
            item = self.redo_stack[-1]
            self._gesture = None
            n = self._apply(item, forward=True)
            self.redo_stack.pop()
            self.undo_stack.append(item)
            return n

    def reload(self, recipe_path=None, *, keep_sets=()):
        """Read the recipe again (after it was saved); the changes it now holds are dropped
        from the session's own, as are the start-up ``--set`` values but ``keep_sets``."""
        with self._lock:
            recipe = load_recipe(recipe_path or self.recipe.path)
            self.file_recipe = self.recipe = recipe
            self.base_sets = list(keep_sets)
            self._gesture = None
            self.changes = OrderedDict()
            self.plan = self._plan(self.changes)
            self._sync_states()
            self.change += 1
            self._cancel_running()
            self._bump()
            return self.change

    # -- work ----------------------------------------------------------------------------------
    def request(self, nid: str, after: int = 0) -> cf.Future:
        """A future of the node's :class:`NodeValues` under change ``after`` or a later
        one."""
        fut: cf.Future = cf.Future()
        with self._lock:
            if nid not in self.recipe.nodes:
                raise OverrideError(f"no node '{str(nid)[:40]}' in the recipe"
                                    + did_you_mean(str(nid), self.recipe.nodes),
                                    file=self.recipe.file, field="node")
            if after > self.change:
                raise OverrideError(f"change {after} has not been made (the last is "
                                    f"{self.change})", field="after")
            self._pending.setdefault(nid, []).append((after, fut))
            if self.nodes[nid].state not in ("running",):
                self.nodes[nid].state = "queued"
            self._bump()
            self._wake.notify_all()
        return fut

    def result(self, nid: str, after: int = 0, timeout: float | None = None) -> NodeValues:
        return self.request(nid, after).result(timeout)

    def submit(self, fn) -> cf.Future:
        """Run ``fn()`` on the worker, between previews (not cancelled by changes)."""
        fut: cf.Future = cf.Future()
        with self._lock:
            self._jobs.append((fn, fut))
            self._wake.notify_all()
        return fut

    def close(self):
        """Stop the worker; results waiting to be written to the disk cache are written."""
        with self._lock:
            self._stop = True
            self._cancel_running()
            self._wake.notify_all()
        self._worker.join(timeout=10)
        self.store.flush()

    def _cancel_running(self):
        if self._running is not None:
            self._running[1].set()

    def _bump(self):
        self.version += 1

    def _loop(self):
        while True:
            with self._lock:
                while not self._stop and not self._pending and not self._jobs:
                    self._wake.wait()
                if self._stop:
                    for waiters in self._pending.values():
                        for _, fut in waiters:
                            fut.cancel()
                    return
                if self._jobs:
                    fn, fut = self._jobs.pop(0)
                    job = None
                else:
                    nid, waiters = self._pending.popitem(last=False)
                    plan, change = self.plan, self.change
                    event = threading.Event()
                    self._running = (nid, event)
                    job = (nid, waiters, plan, change, event)
            # the disk cache is written between bursts of work, not while the next results
            # are computed (graph/cache/memory.py: pause_writes)
            self.store.pause_writes()
            try:
                if job is None:
                    if fut.set_running_or_notify_cancel():
                        try:
                            fut.set_result(fn())
                        except BaseException as exc:  # noqa: BLE001 - handed to the waiter
                            fut.set_exception(exc)
                else:
                    self._run(*job)
            finally:
                self.store.resume_writes(WRITE_AFTER_IDLE)

    def _run(self, nid, waiters, plan: Plan, change: int, event: threading.Event):
        target = nx.ancestors(plan.graph, nid) | {nid}
        steps = [s for s in plan.steps if s.id in target]
        sub = dataclasses.replace(plan, steps=steps, skipped=[], outputs=[])
        got: dict = {}

        def progress(node, done, total):
            st = self.nodes.get(node)
            if st is not None:
                st.done, st.total = done, total
                self._bump()

        # a node computed for this change and read back for another request of the same
        # change stays "computed", with the seconds it took
        def computed_now(st):
            return st.state == "computed" and st.change == change

        # a restructure may remove a node while this older plan still runs (it is cancelled)
        def on_start(step):
            with self._lock:
                st = self.nodes.get(step.id)
                if st is not None and not computed_now(st):
                    st.state, st.done, st.total, st.error = "running", 0, 0, None
                    self._bump()

        def on_done(step, result, values):
            with self._lock:
                st = self.nodes.get(step.id)
                if st is not None and not (result.status == "cached" and computed_now(st)):
                    st.state, st.seconds, st.change = result.status, result.seconds, change
                    self._bump()
            if step.id == nid:
                got["result"] = NodeValues(nid, change, result.key, dict(values),
                                           {p.name: p.type for p in step.spec.outputs})

        ctx = Context(quiet=True, cancel=event, on_progress=progress,
                      on_warning=self._warned)
        if self.max_pixels:
            ctx.max_pixels = self.max_pixels
        try:
            execute(sub, self.store, ctx, on_start=on_start, on_done=on_done)
        except Cancelled:
            with self._lock:
                for st in self.nodes.values():
                    if st.state == "running":
                        st.state = "cancelled"
                self._running = None
                if nid not in self.recipe.nodes:  # removed by a restructure meanwhile
                    _gone(nid, waiters, self.recipe.file)
                else:  # run again with the newest params; the waiters keep waiting
                    self._pending.setdefault(nid, [])[:0] = waiters
                    self._pending.move_to_end(nid, last=False)
                self._bump()
            return
        except BaseException as exc:  # noqa: BLE001 - shown next to its node, handed on
            info = error_info(exc)
            with self._lock:
                bad = info.get("node")
                if bad in self.nodes:
                    self.nodes[bad].state, self.nodes[bad].error = "failed", info
                    self.nodes[bad].change = change
                for st in self.nodes.values():
                    if st.state == "running":
                        st.state = "idle"
                if nid in self.nodes and nid != bad and self.nodes[nid].state == "queued":
                    self.nodes[nid].state = "idle"  # shown blocked by the failed node
                self._running = None
                self._bump()
            for _, fut in waiters:
                if not fut.done():
                    fut.set_exception(exc)
            return
        with self._lock:
            self._running = None
        for _, fut in waiters:
            if not fut.done():
                fut.set_result(got["result"])

    def _blocked(self) -> dict:
        """Node -> the failed node upstream that keeps it from running (the nearest one)."""
        failed = [n for n, st in self.nodes.items() if st.state == "failed"]
        out = {}
        g = self.plan.graph
        for f in failed:
            if f not in g:
                continue
            for d in nx.descendants(g, f):
                if d not in out or nx.has_path(g, out[d], f):
                    out[d] = f
        return out

    def warn(self, text: str):
        """A warning the status lists (as the nodes' own warnings)."""
        self._warned(text)

    def _warned(self, text):
        with self._lock:
            if text not in self.warnings:
                self.warnings.append(text)
                del self.warnings[:-50]
                self._bump()

    # -- views ---------------------------------------------------------------------------------
    def status(self) -> dict:
        with self._lock:
            return {"change": self.change, "version": self.version,
                    "running": self._running[0] if self._running else None,
                    "queued": list(self._pending),
                    "undo": len(self.undo_stack), "redo": len(self.redo_stack),
                    "changed": [{"node": n, "param": p} for (n, p) in self.changes],
                    "history": {"done": [_label(i) for i in self.undo_stack],
                                "undone": [_label(i) for i in reversed(self.redo_stack)]},
                    "startup": [ov.text for ov in self.base_sets],
                    "blocked": self._blocked(),
                    "warnings": list(self.warnings),
                    "nodes": {nid: st.as_dict() for nid, st in self.nodes.items()},
                    "memory": self.store.memory(),
                    "time": time.time()}



def _label(item) -> str:
    """A short label of one undo step (the history the page lists)."""
    if item[0] == "param":
        text = _yaml_text(item[4])
        return f"{item[1]}.{item[2]} = {text if len(text) <= 40 else text[:37] + '...'}"
    if item[0] == "nodes":
        added = [n for n, e in item[2].items() if e is not None and item[1].get(n) is None]
        removed = [n for n, e in item[2].items() if e is None]
        return ("add " + ", ".join(added) if added else
                "remove " + ", ".join(removed) if removed else
                "rewire " + ", ".join(item[2]))
    return item[2] or f"{len(item[1])} changes"


def _gone(nid: str, waiters, file: str):
    for _, fut in waiters:
        if not fut.done():
            fut.set_exception(OverrideError(f"node '{nid}' was removed from the recipe",
                                            file=file, node=nid, field="node"))


def _place(nodes: dict, entries: dict) -> dict:
    """``nodes`` with ``entries`` applied (None removes); a new node goes just before the first
    node (in the new order) that reads it, else last."""
    out = {nid: entries.get(nid, e) for nid, e in nodes.items()}
    out = {nid: e for nid, e in out.items() if e is not None}
    for nid, entry in entries.items():
        if entry is None or nid in nodes:
            continue
        readers = [o for o, e in out.items()
                   if any(r.split(".", 1)[0] == nid for r in e.inputs.values())]
        if not readers:
            out[nid] = entry
            continue
        items = list(out.items())
        at = [k for k, _ in items].index(readers[0])
        out = dict(items[:at] + [(nid, entry)] + items[at:])
    return out


def _fresh_id(base: str, taken, fallback: str) -> str:
    """``base`` (or ``base_2``, ``base_3``, ...) as a node id no node has; ``fallback`` stands
    for a ``base`` that is no node id."""
    base = base[:60] if ID_RE.match(base) else fallback
    if base not in taken:
        return base
    n = 2
    while f"{base}_{n}" in taken:
        n += 1
    return f"{base}_{n}"


def _yaml_text(value) -> str:
    import json

    return json.dumps(value) if not isinstance(value, str) else value
