"""Planning: a recipe and its resolved params become an ordered list of steps (networkx).

:func:`prepare` is the one path from a recipe to its plan (read the recipe, resolve its
params, :func:`build_plan`): the command line, the Python API, the studio's session, sweeps
and the install's warm-up all plan through it, so the same recipe, presets, overrides and
``cwd`` give the same plan everywhere.

Checks everything that can be checked without computing: node and port references, port
types, missing required inputs, cycles, output names and extensions, input files present.
Only the nodes some output needs become steps; the others are reported ``skipped``.
"""

from __future__ import annotations

import pathlib
import posixpath
from dataclasses import dataclass

import networkx as nx

from .errors import (CycleError, DanglingReferenceError, InputFileError, MissingInputError,
                     OutputError, ParamError, PortTypeError, UserError, clip, did_you_mean)
from .node import NodeSpec
from .params import PRESET_DIR, Resolved, overrides, resolve
from .recipe import Recipe, load_recipe, parse_ref
from .registry import Registry, Writer, default_registry
from .files import NAME_BYTES, OUTPUT_INDEX
from .types import ANY


@dataclass(frozen=True)
class Source:
    node: str
    port: str


@dataclass
class Step:
    id: str
    spec: NodeSpec
    params: dict
    inputs: dict[str, Source]  # connected input port -> upstream output


@dataclass
class OutputPlan:
    name: str  # relative path inside the output folder (posix)
    source: Source
    type: str
    writer: Writer

    @property
    def ref(self) -> str:
        return f"{self.source.node}.{self.source.port}"


@dataclass
class Plan:
    recipe: Recipe
    resolved: Resolved
    steps: list[Step]  # in execution order
    skipped: list[str]
    outputs: list[OutputPlan]
    graph: nx.DiGraph
    wiring: dict[str, dict[str, Source]]  # every node's connected inputs, skipped ones too

    def step(self, nid: str) -> Step | None:
        """The step of node ``nid``, or None when the plan does not compute it (skipped, or
        no such node)."""
        return next((s for s in self.steps if s.id == nid), None)


def safe_output_name(name: str) -> str | None:
    """The normalised relative path of an output name, or None if it would leave the folder."""
    if not name or name.startswith(("/", "\\", "~")) or "\\" in name or ":" in name:
        return None
    norm = posixpath.normpath(name)
    if norm.startswith("..") or norm in (".", "") or any(p == ".." for p in name.split("/")):
        return None
    return norm


def build_plan(recipe: Recipe, resolved: Resolved, registry: Registry,
               check_files: bool = True, max_pixels: int | None = None) -> Plan:
    file = recipe.file
    specs = {nid: registry.get(e.type) for nid, e in recipe.nodes.items()}
    graph = nx.DiGraph()
    graph.add_nodes_from(recipe.nodes)

    def source_of(ref, *, node, field, line) -> Source:
        nid, port = parse_ref(ref, file=file, node=node, field=field, line=line)
        if nid not in recipe.nodes:
            raise DanglingReferenceError(
                f"reference '{ref}' names no node" + did_you_mean(nid, recipe.nodes),
                file=file, node=node, field=field, line=line)
        spec = specs[nid]
        if port is None:
            port = spec.outputs[0].name
        elif spec.output(port) is None:
            raise DanglingReferenceError(
                f"node '{nid}' ({spec.type}) has no output '{port}'"
                + did_you_mean(port, [p.name for p in spec.outputs])
                + f"; outputs: {', '.join(p.name for p in spec.outputs)}",
                file=file, node=node, field=field, line=line)
        return Source(nid, port)

    wiring: dict[str, dict[str, Source]] = {}
    for nid, entry in recipe.nodes.items():
        spec = specs[nid]
        wiring[nid] = {}
        for port, ref in entry.inputs.items():
            line = entry.input_lines.get(port, entry.line)
            decl = spec.input(port)
            if decl is None:
                raise DanglingReferenceError(
                    f"node type '{spec.type}' has no input '{port}'"
                    + did_you_mean(port, [p.name for p in spec.inputs])
                    + (f"; inputs: {', '.join(p.name for p in spec.inputs)}" if spec.inputs
                       else "; it takes no inputs"),
                    file=file, node=nid, field=f"in.{port}", line=line)
            src = source_of(ref, node=nid, field=f"in.{port}", line=line)
            src_type = specs[src.node].output(src.port).type
            if src_type != decl.type and decl.type != ANY:
                raise PortTypeError(
                    f"'{src.node}.{src.port}' is {src_type} but input '{port}' of "
                    f"{spec.type} takes {decl.type}", file=file, node=nid, field=f"in.{port}",
                    line=line)
            wiring[nid][port] = src
            graph.add_edge(src.node, nid)
        for decl in spec.inputs:
            if not decl.optional and decl.name not in wiring[nid]:
                raise MissingInputError(
                    f"required input '{decl.name}' ({decl.type}) is not connected",
                    file=file, node=nid, field=f"in.{decl.name}", line=entry.line)
        if spec.check is not None:
            try:
                spec.check(dict(resolved.values[nid]), set(wiring[nid]))
            except ParamError as exc:
                line = entry.param_lines.get(exc.field, entry.line)
                exc.field = spec.qualify(exc.field)
                raise exc.located(file=file, node=nid, line=line)

    try:
        cycle = nx.find_cycle(graph)
    except nx.NetworkXNoCycle:
        cycle = None
    if cycle:
        path = " -> ".join([e[0] for e in cycle] + [cycle[0][0]])
        first = cycle[0][1]
        raise CycleError(f"the nodes form a cycle: {path}", file=file, node=first, field="in",
                         line=recipe.nodes[first].line)

    outputs: list[OutputPlan] = []
    seen: set[str] = set()
    for oname, entry in recipe.outputs.items():
        where = dict(file=file, field=f"outputs.{oname}".replace("\0", "\\0"), line=entry.line)
        if "\0" in oname:
            raise OutputError("an output name contains a NUL byte", **where)
        norm = safe_output_name(oname)
        if norm is None:
            raise OutputError(f"output name '{clip(oname, 80)}' must be a relative path inside "
                              "the output folder", **where)
        if any(len(part.encode("utf-8", "surrogateescape")) > NAME_BYTES
               for part in norm.split("/")):
            raise OutputError(f"a name in output '{clip(oname, 80)}' is longer than {NAME_BYTES} "
                              "bytes", **where)
        if norm in seen:
            raise OutputError(f"output '{clip(oname, 80)}' is named twice", **where)
        if norm == OUTPUT_INDEX:
            raise OutputError(f"{OUTPUT_INDEX} is the output folder's record of what it holds; "
                              "name the output otherwise", **where)
        clash = next((o for o in seen if norm.startswith(o + "/") or o.startswith(norm + "/")),
                     None)
        if clash:
            raise OutputError(f"output '{clip(oname, 80)}' and output '{clip(clash, 80)}' need the "
                              "same path as a file and as a folder", **where)
        seen.add(norm)
        src = source_of(entry.ref, node=None, field=f"outputs.{oname}", line=entry.line)
        otype = specs[src.node].output(src.port).type
        ext = pathlib.PurePosixPath(norm).suffix.lower().lstrip(".")
        w = registry.writer_for(otype, ext)
        if w is None:
            exts = ", ".join("." + e for e in registry.extensions(otype)) or "none"
            raise OutputError(f"'{entry.ref}' is {otype}, which cannot be written as "
                              f"'.{ext}' (use {exts})" if ext else
                              f"output '{oname}' needs an extension ({exts})",
                              node=src.node, **where)
        outputs.append(OutputPlan(norm, src, otype, w))

    if recipe.outputs:
        needed = set()
        for o in outputs:
            needed.add(o.source.node)
            needed |= nx.ancestors(graph, o.source.node)
    else:
        needed = set(recipe.nodes)

    order = list(nx.lexicographical_topological_sort(graph))
    steps, skipped = [], []
    for nid in order:
        if nid not in needed:
            skipped.append(nid)
            continue
        steps.append(Step(nid, specs[nid], resolved.values[nid], wiring[nid]))

    if check_files:
        for step in steps:
            entry = recipe.nodes[step.id]
            for decl in step.spec.params:
                value = step.params.get(decl.name)
                if decl.kind == "path" and value is not None:
                    p = pathlib.Path(value)
                    field = f"params.{decl.name}"
                    if not p.exists():
                        raise InputFileError(f"file not found: {value}", file=file, node=step.id,
                                             field=field,
                                             line=entry.param_lines.get(decl.name, entry.line))
                    if not p.is_file():
                        raise InputFileError(f"not a file: {value}", file=file, node=step.id,
                                             field=field,
                                             line=entry.param_lines.get(decl.name, entry.line))
                    if max_pixels is not None and decl.probe is not None:
                        try:
                            decl.probe(str(p), max_pixels)
                        except UserError as exc:
                            raise exc.located(file=file, node=step.id, field=field,
                                              line=entry.param_lines.get(decl.name,
                                                                         entry.line))
    return Plan(recipe=recipe, resolved=resolved, steps=steps, skipped=skipped, outputs=outputs,
                graph=graph, wiring=wiring)


def prepare(recipe, registry: Registry | None = None, *, presets=(), sets=None,
            preset_search=None, cwd=None, check_files: bool = True,
            max_pixels: int | None = None) -> Plan:
    """Read a recipe, resolve its params and plan it, computing nothing (``relief validate``).

    - ``recipe``: a recipe file's path, or a :class:`~graph.recipe.Recipe` already read (the
      live session's, which may differ from its file);
    - ``registry``: the node vocabulary (default: the ``nodes`` package's);
    - ``presets``: preset names or paths, applied as ``--preset`` (above the recipe's params);
    - ``sets``: overrides as ``--set``, in any form :func:`graph.params.overrides` takes
      (``{"relief.lambda": 0.5}``, ``["relief.lambda=0.5"]``, :class:`Override` objects);
    - ``preset_search``: the folders a preset named without a path is looked up in, after
      ``presets/`` beside the recipe (default: ``[PRESET_DIR]``, the project's presets);
    - ``cwd``: the folder that paths given with the command are relative to: a relative
      ``path`` value in ``sets`` and a ``presets`` entry given as a path (default: the working
      folder at this call). Paths inside the recipe or a preset file are relative to that
      file's folder, whatever ``cwd``;
    - ``check_files``: input files must exist; with ``max_pixels``, input images are also held
      to that many pixels from their headers.

    Raises a :class:`~graph.errors.UserError` for any mistake, as ``relief validate`` reports
    it.
    """
    if registry is None:
        registry = default_registry()
    if not isinstance(recipe, Recipe):
        recipe = load_recipe(recipe)
    search = [PRESET_DIR] if preset_search is None else [pathlib.Path(p) for p in preset_search]
    resolved = resolve(recipe, registry, cli_presets=list(presets), sets=overrides(sets),
                       preset_search=search,
                       cwd=pathlib.Path(cwd) if cwd is not None else None)
    return build_plan(recipe, resolved, registry, check_files=check_files,
                      max_pixels=max_pixels)


def to_mermaid(plan: Plan) -> str:
    lines = ["flowchart LR"]
    for nid, entry in plan.recipe.nodes.items():
        lines.append(f'    {nid}["{nid}<br/>{entry.type}"]')
    for nid in plan.recipe.nodes:
        for port, src in _wires(plan, nid):
            lines.append(f"    {src.node} -- \"{src.port} → {port}\" --> {nid}")
    for o in plan.outputs:
        oid = "out_" + "".join(c if c.isalnum() else "_" for c in o.name)
        lines.append(f'    {oid}[/"{o.name}"/]')
        lines.append(f"    {o.source.node} -- {o.source.port} --> {oid}")
    return "\n".join(lines) + "\n"


def to_dot(plan: Plan) -> str:
    lines = [f'digraph "{plan.recipe.name}" {{', "    rankdir=LR;", "    node [shape=box];"]
    for nid, entry in plan.recipe.nodes.items():
        style = ', style=dashed' if nid in plan.skipped else ""
        lines.append(f'    "{nid}" [label="{nid}\\n{entry.type}"{style}];')
    for nid in plan.recipe.nodes:
        for port, src in _wires(plan, nid):
            lines.append(f'    "{src.node}" -> "{nid}" [label="{src.port} → {port}"];')
    for o in plan.outputs:
        lines.append(f'    "{o.name}" [shape=note];')
        lines.append(f'    "{o.source.node}" -> "{o.name}" [label="{o.source.port}"];')
    lines.append("}")
    return "\n".join(lines) + "\n"


def _wires(plan: Plan, nid: str):
    return list(plan.wiring[nid].items())
