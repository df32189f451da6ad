"""Recipe files: safe YAML with line numbers, duplicate keys refused, structure checked.

A recipe is read into a :class:`Recipe` and nothing more: node types, params and references are
checked against the registry later, by :mod:`graph.plan`.
"""

from __future__ import annotations

import hashlib
import pathlib
import re
from dataclasses import dataclass, field

import yaml

from .errors import (InputFileError, RecipeSchemaError, RecipeSyntaxError, clip, did_you_mean,
                     quote)

ID_RE = re.compile(r"^[a-z][a-z0-9_]*$")
REF_RE = re.compile(r"^([a-z][a-z0-9_]*)(?:\.([a-z][a-z0-9_]*))?$")

RECIPE_KEYS = ("version", "name", "description", "presets", "nodes", "outputs")
NODE_KEYS = ("type", "in", "params")


class LineDict(dict):
    """A dict that remembers the line of the mapping and of each of its keys (1-based)."""

    line: int | None = None
    lines: dict

    def line_of(self, key) -> int | None:
        return self.lines.get(key, self.line)


MAX_DEPTH = 64  # nested collections deeper than this are refused
MAX_ALIAS_NODES = 10_000  # what aliases may add to a document, counted as expanded nodes
MAX_RECIPE_BYTES = 4 * 2**20  # a recipe or preset file larger than this is refused


class _Loader(yaml.SafeLoader):
    """Safe YAML (no Python tags) that refuses duplicate keys and records line numbers.

    It also bounds what a small hostile file can cost: collections nested deeper than
    ``MAX_DEPTH`` are refused while composing (before any recursion limit is near), and so is a
    document whose aliases would expand it by more than ``MAX_ALIAS_NODES`` nodes ("billion
    laughs"): every later step (checks, error messages, keys) walks values in full.
    """

    _depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.events.AliasEvent):
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise RecipeSyntaxError(f"the YAML is nested more than {MAX_DEPTH} levels deep",
                                        line=mark.line + 1)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self):
        node = super().compose_document()
        _check_expansion(node)
        return node


def _check_expansion(root):
    """Refuse a composed document whose aliases expand it beyond the bound (or into a cycle)."""
    sizes: dict[int, int] = {}
    distinct = 0
    # iterative post-order walk; a node met again (through an alias) costs its memoised size
    stack = [(root, False)]
    on_path: set[int] = set()
    while stack:
        node, done = stack.pop()
        nid = id(node)
        if done:
            on_path.discard(nid)
            children = _children(node)
            sizes[nid] = 1 + sum(sizes[id(c)] for c in children)
            continue
        if nid in sizes:
            continue
        if nid in on_path:
            raise RecipeSyntaxError("an alias refers to the collection that contains it",
                                    line=node.start_mark.line + 1)
        distinct += 1
        on_path.add(nid)
        stack.append((node, True))
        for child in _children(node):
            if id(child) not in sizes:
                stack.append((child, False))
    if sizes.get(id(root), 0) - distinct > MAX_ALIAS_NODES:
        raise RecipeSyntaxError(f"aliases expand the document by more than {MAX_ALIAS_NODES} "
                                "values (an alias bomb?)", line=root.start_mark.line + 1)


def _children(node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [x for pair in node.value for x in pair]
    return []


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False):
    loader.flatten_mapping(node)
    result = LineDict()
    result.line = node.start_mark.line + 1
    result.lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise RecipeSyntaxError("a mapping key must be a plain value",
                                    line=key_node.start_mark.line + 1) from None
        if key in result:
            raise RecipeSyntaxError(f"duplicate key '{clip(key, 80)}'",
                                    line=key_node.start_mark.line + 1)
        result[key] = loader.construct_object(value_node, deep=True)
        result.lines[key] = key_node.start_mark.line + 1
    return result


def _construct_int(loader: _Loader, node: yaml.ScalarNode):
    """An integer, refused as a user's mistake when Python will not convert it (more than
    ``sys.get_int_max_str_digits()`` digits, 4300 by default)."""
    try:
        return yaml.SafeLoader.construct_yaml_int(loader, node)
    except ValueError:
        digits = sum(c.isdigit() for c in str(node.value))
        raise RecipeSyntaxError(f"an integer of {digits} digits is longer than can be read",
                                line=node.start_mark.line + 1) from None


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)
# YAML 1.1 reads 1e-3 (no dot) as a string; users mean a number, as YAML 1.2 reads it
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def load_yaml(text: str, file: str):
    """Parse ``text`` as safe YAML, raising :class:`RecipeSyntaxError` with file and line."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader derives from SafeLoader
    except RecipeSyntaxError as exc:
        raise exc.located(file=file)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        if "could not determine a constructor" in str(exc):
            tag = str(exc).split("tag '")[-1].split("'")[0] if "tag '" in str(exc) else "?"
            problem = f"tag {tag} is not allowed (only plain YAML is read)"
        raise RecipeSyntaxError(f"invalid YAML: {problem}", file=file,
                                line=mark.line + 1 if mark else None) from None


def read_text(path: pathlib.Path, what: str = "recipe") -> tuple[str, bytes]:
    """The text and bytes of a recipe or preset: a regular file of at most
    ``MAX_RECIPE_BYTES`` (a FIFO, a device or ``/dev/zero`` is refused without blocking)."""
    import os
    import stat

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise InputFileError(f"{what} file not found", file=str(path)) from None
    except IsADirectoryError:
        raise InputFileError(f"{what} path is a folder, not a file", file=str(path)) from None
    except OSError as exc:
        raise InputFileError(f"cannot read {what} file: {exc.strerror}", file=str(path)) from None
    st = os.fstat(fd)
    if stat.S_ISDIR(st.st_mode):  # before fdopen, which refuses a folder with its own error
        os.close(fd)
        raise InputFileError(f"{what} path is a folder, not a file", file=str(path))
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(st.st_mode):
            raise InputFileError(f"{what} path is not a regular file (a pipe or a device?)",
                                 file=str(path))
        if st.st_size > MAX_RECIPE_BYTES:
            raise InputFileError(f"{what} file is {st.st_size} bytes; the limit is "
                                 f"{MAX_RECIPE_BYTES}", file=str(path))
        try:
            data = fh.read(MAX_RECIPE_BYTES + 1)
        except OSError as exc:
            raise InputFileError(f"cannot read {what} file: {exc.strerror}",
                                 file=str(path)) from None
    if len(data) > MAX_RECIPE_BYTES:
        raise InputFileError(f"{what} file is larger than the limit of {MAX_RECIPE_BYTES} bytes",
                             file=str(path))
    try:
        return data.decode("utf-8"), data
    except UnicodeDecodeError:
        raise RecipeSyntaxError(f"{what} file is not UTF-8 text", file=str(path)) from None


@dataclass
class NodeEntry:
    id: str
    type: str
    inputs: dict[str, str]
    params: dict
    line: int | None = None
    input_lines: dict = field(default_factory=dict)
    param_lines: dict = field(default_factory=dict)


@dataclass
class OutputEntry:
    name: str
    ref: str
    line: int | None = None


@dataclass
class Recipe:
    path: pathlib.Path
    name: str
    description: str
    presets: list[str]
    nodes: dict[str, NodeEntry]
    outputs: dict[str, OutputEntry]
    sha256: str
    presets_line: int | None = None

    @property
    def file(self) -> str:
        return str(self.path)

    @property
    def folder(self) -> pathlib.Path:
        return self.path.resolve().parent


def parse_ref(ref, *, file: str, node: str | None, field: str, line: int | None):
    """Split ``"<id>"`` or ``"<id>.<port>"`` into (id, port or None)."""
    m = REF_RE.match(ref) if isinstance(ref, str) else None
    if not m:
        raise RecipeSchemaError(f"bad reference {quote(ref)}: expected '<node id>' or "
                                "'<node id>.<port>'", file=file, node=node, field=field, line=line)
    return m.group(1), m.group(2)


def load_recipe(path) -> Recipe:
    """Read and structurally check a recipe file."""
    path = pathlib.Path(path)
    file = str(path)
    text, data = read_text(path)
    doc = load_yaml(text, file)
    if doc is None:
        raise RecipeSchemaError("the recipe is empty", file=file)
    if not isinstance(doc, dict):
        raise RecipeSchemaError("a recipe must be a mapping with 'version' and 'nodes'", file=file,
                                line=1)

    def fail(msg, line=None, node=None, fld=None, cls=RecipeSchemaError):
        raise cls(msg, file=file, line=line, node=node, field=fld)

    for key in doc:
        if key not in RECIPE_KEYS:
            fail(f"unknown top-level key '{key}'" + did_you_mean(key, RECIPE_KEYS),
                 doc.line_of(key), fld=str(key))
    if "version" not in doc:
        fail("'version: 1' is required", doc.line, fld="version")
    if doc["version"] != 1 or isinstance(doc["version"], bool):
        fail(f"unsupported version {quote(doc['version'])}: this engine reads version 1",
             doc.line_of("version"), fld="version")

    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not name.strip() or "/" in name or name in (".", ".."):
        fail("name must be a non-empty string without '/'", doc.line_of("name"), fld="name")
    description = doc.get("description", "") or ""
    if not isinstance(description, str):
        fail("description must be a string", doc.line_of("description"), fld="description")

    presets = doc.get("presets", []) or []
    if isinstance(presets, str):
        presets = [presets]
    if not isinstance(presets, list) or not all(isinstance(p, str) and p for p in presets):
        fail("presets must be a list of preset names or paths", doc.line_of("presets"),
             fld="presets")

    if "nodes" not in doc:
        fail("the recipe has no 'nodes' section", doc.line, fld="nodes")
    raw_nodes = doc["nodes"]
    if not isinstance(raw_nodes, dict) or not raw_nodes:
        fail("'nodes' must be a non-empty mapping of node id to node", doc.line_of("nodes"),
             fld="nodes")

    nodes: dict[str, NodeEntry] = {}
    for nid, body in raw_nodes.items():
        line = raw_nodes.line_of(nid)
        if not isinstance(nid, str) or not ID_RE.match(nid):
            fail(f"bad node id {quote(nid)}: ids match [a-z][a-z0-9_]*", line, fld="id")
        if not isinstance(body, dict):
            fail("a node must be a mapping with 'type' (and 'in', 'params')", line, nid)
        for key in body:
            if key not in NODE_KEYS:
                fail(f"unknown key '{key}'" + did_you_mean(key, NODE_KEYS),
                     body.line_of(key), nid, str(key))
        ntype = body.get("type")
        if not isinstance(ntype, str) or not ntype:
            fail("'type' is required", body.line_of("type"), nid, "type")
        ins = body.get("in", {}) or {}
        if not isinstance(ins, dict):
            fail("'in' must be a mapping of input port to reference", body.line_of("in"), nid,
                 "in")
        inputs = {}
        for port, ref in ins.items():
            pline = ins.line_of(port) if isinstance(ins, LineDict) else line
            if not isinstance(port, str):
                fail(f"bad input port name {quote(port)}", pline, nid, "in")
            parse_ref(ref, file=file, node=nid, field=f"in.{port}", line=pline)
            inputs[port] = ref
        params = body.get("params", {}) or {}
        if not isinstance(params, dict):
            fail("'params' must be a mapping of name to value", body.line_of("params"), nid,
                 "params")
        nodes[nid] = NodeEntry(
            id=nid, type=ntype, inputs=inputs, params=dict(params), line=line,
            input_lines=dict(getattr(ins, "lines", {})),
            param_lines=dict(getattr(params, "lines", {})),
        )

    outputs: dict[str, OutputEntry] = {}
    raw_out = doc.get("outputs", {}) or {}
    if not isinstance(raw_out, dict):
        fail("'outputs' must be a mapping of file name to reference", doc.line_of("outputs"),
             fld="outputs")
    for oname, ref in raw_out.items():
        oline = raw_out.line_of(oname)
        if not isinstance(oname, str) or not oname:
            fail(f"bad output name {quote(oname)}", oline, fld="outputs")
        parse_ref(ref, file=file, node=None, field=f"outputs.{oname}", line=oline)
        outputs[oname] = OutputEntry(oname, ref, oline)

    return Recipe(path=path, name=name, description=description, presets=list(presets),
                  nodes=nodes, outputs=outputs, sha256=hashlib.sha256(data).hexdigest(),
                  presets_line=doc.line_of("presets"))
