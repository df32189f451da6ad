"""Parameter resolution: defaults < recipe presets < recipe params < ``--preset`` < ``--set``.

Presets set params by node type; ``--set ID.PARAM=VALUE`` sets one node's param, VALUE read as
YAML. Every value is checked against its declaration; unknown names get a did-you-mean.
Relative ``path`` params resolve against the folder of the file that set them (the recipe's or
the preset's); a ``--set`` path (and a ``--preset`` given as a path) against the caller's folder,
``cwd`` (the working folder unless told otherwise).

A preset named without a path is looked up in ``presets/`` beside the recipe, then in the
search folders; the command line, the Python API and the studio search :data:`PRESET_DIR`.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass, field

from .errors import (OverrideError, ParamError, PresetError, RecipeSyntaxError,
                     UnknownNodeTypeError, clip, did_you_mean, quote)
from .recipe import ID_RE, MAX_DEPTH, Recipe, load_yaml, read_text
from .registry import Registry
from .template import expand_references

#: The project's shared presets folder (``graphs/presets``), searched after ``presets/`` beside
#: the recipe for a preset named without a path.
PRESET_DIR = pathlib.Path(__file__).resolve().parents[1] / "graphs" / "presets"


@dataclass
class Preset:
    name: str
    path: pathlib.Path
    description: str
    params: dict  # node type -> {param: value}
    lines: dict  # (type, param) -> line
    recipes: list  # the recipes (names) the preset is made for; informative


def find_preset(name: str, search: list[pathlib.Path], base: pathlib.Path) -> pathlib.Path | None:
    """A preset given as a path (relative to ``base``) or as a NAME in the search folders."""
    if name.endswith((".yaml", ".yml")) or "/" in name or os.sep in name:
        p = pathlib.Path(name).expanduser()
        p = p if p.is_absolute() else base / p
        return p if p.is_file() else None
    for folder in search:
        for ext in (".yaml", ".yml"):
            p = folder / f"{name}{ext}"
            if p.is_file():
                return p
    return None


def available_presets(search: list[pathlib.Path]) -> dict[str, pathlib.Path]:
    found: dict[str, pathlib.Path] = {}
    for folder in search:
        if folder.is_dir():
            for p in sorted(folder.glob("*.y*ml")):
                found.setdefault(p.stem, p)
    return found


def load_preset(name: str, search: list[pathlib.Path], base: pathlib.Path,
                registry: Registry, *, file: str | None = None, line: int | None = None,
                field: str = "presets") -> Preset:
    path = find_preset(name, search, base)
    if path is None:
        names = available_presets(search)
        raise PresetError(f"unknown preset '{name}'" + did_you_mean(name, names)
                          + (f"; available: {', '.join(names)}" if names else ""),
                          file=file, line=line, field=field)
    pfile = str(path)
    text, _ = read_text(path, "preset")
    doc = load_yaml(text, pfile)
    if not isinstance(doc, dict) or not isinstance(doc.get("params", {}), dict):
        raise PresetError("a preset is a mapping {description: ..., params: {TYPE: {PARAM: "
                          "VALUE}}}", file=pfile, line=1)
    keys = ("description", "params", "recipes")
    for key in doc:
        if key not in keys:
            raise PresetError(f"unknown key '{key}'" + did_you_mean(key, keys),
                              file=pfile, line=doc.line_of(key), field=str(key))
    recipes = doc.get("recipes") or []
    if not isinstance(recipes, list) or not all(isinstance(r, str) for r in recipes):
        raise PresetError("recipes must be a list of recipe names", file=pfile,
                          line=doc.line_of("recipes"), field="recipes")
    params, lines = {}, {}
    raw = doc.get("params") or {}
    for ntype, values in raw.items():
        tline = raw.line_of(ntype)
        try:
            spec = registry.get(ntype)
        except UnknownNodeTypeError as exc:
            raise exc.located(file=pfile, line=tline, field=f"params.{ntype}")
        if not isinstance(values, dict):
            raise PresetError(f"params of '{ntype}' must be a mapping", file=pfile, line=tline,
                              field=f"params.{ntype}")
        for pname, value in values.items():
            pline = values.line_of(pname)
            decl = spec.param(pname)
            if decl is None:
                raise ParamError(f"node type '{ntype}' has no param '{pname}'"
                                 + did_you_mean(pname, [p.name for p in spec.params]),
                                 file=pfile, line=pline, field=f"params.{ntype}.{pname}")
            try:
                decl.check(value)
            except ParamError as exc:
                raise exc.located(file=pfile, line=pline, field=f"params.{ntype}.{pname}")
            lines[(ntype, pname)] = pline
        params[ntype] = dict(values)
    return Preset(name=path.stem, path=path, description=str(doc.get("description", "") or ""),
                  params=params, lines=lines, recipes=list(recipes))


@dataclass(frozen=True)
class Override:
    node: str
    param: str
    value: object
    text: str


def parse_set(text: str) -> Override:
    """Parse one ``ID.PARAM=VALUE`` (VALUE is YAML)."""
    if "=" not in text:
        raise OverrideError("expected ID.PARAM=VALUE", field=f"--set {quote(text)}")
    lhs, rhs = text.split("=", 1)
    parts = lhs.strip().split(".")
    if len(parts) != 2 or not ID_RE.match(parts[0]) or not parts[1]:
        raise OverrideError("expected ID.PARAM=VALUE", field=f"--set {quote(text)}")
    try:
        value = load_yaml(rhs, "--set") if rhs.strip() else None
    except RecipeSyntaxError as exc:
        raise OverrideError(f"the value is not valid YAML ({exc.message})",
                            field=f"--set {quote(text)}") from None
    return Override(parts[0], parts[1], value, text)


def nesting(value, limit: int = MAX_DEPTH) -> int:
    """How deeply lists, tuples and mappings nest in ``value`` (a plain value: 0), counted
    without recursion and only up to ``limit + 1``: a Python value handed to the API may be
    nested far beyond what a recipe's YAML can be. A container shared by several parents is
    walked again only when it is reached deeper than before, so shared sub-lists cost no
    more than their depth times their count."""
    deepest, todo, seen = 0, [(value, 0)], {}
    while todo:
        v, d = todo.pop()
        if isinstance(v, (list, tuple, Mapping)):
            if seen.get(id(v), -1) >= d:
                continue
            seen[id(v)] = d
            d += 1
            deepest = max(deepest, d)
            if deepest > limit:
                return deepest
            todo.extend((x, d) for x in (v.values() if isinstance(v, Mapping) else v))
    return deepest


def overrides(sets) -> list[Override]:
    """``--set``-style overrides from a mapping ``{"id.param": value}`` (values as Python
    objects), from strings ``"id.param=YAML"`` (one or a list), or :class:`Override` objects;
    None gives none."""
    if sets is None:
        return []
    if isinstance(sets, Mapping):
        out = []
        for name, value in sets.items():
            parts = str(name).split(".")
            if len(parts) != 2 or not ID_RE.match(parts[0]) or not parts[1]:
                raise OverrideError(f"{quote(name, 80)}: expected 'ID.PARAM'", field="--set")
            if nesting(value) > MAX_DEPTH:
                raise OverrideError(f"the value of {clip(name, 80)} is nested more than "
                                    f"{MAX_DEPTH} levels deep", field="--set")
            out.append(Override(parts[0], parts[1], value, f"{name}={quote(value)}"))
        return out
    if isinstance(sets, (str, Override)):
        sets = [sets]
    return [s if isinstance(s, Override) else parse_set(str(s)) for s in sets]


@dataclass
class Resolved:
    """The resolved params of every node, and where each value came from."""

    values: dict[str, dict]  # node id -> param -> value (paths absolute)
    sources: dict[str, dict]  # node id -> param -> "default" | "preset NAME" | "recipe" | "--set"
    presets: list[Preset]
    # presets that set types the recipe lacks, or whose values for a node are all overridden
    warnings: list = field(default_factory=list)


def _absolute(value, base: pathlib.Path):
    if value is None:
        return None
    p = pathlib.Path(value).expanduser()
    return str(p if p.is_absolute() else (base / p))


def resolve(recipe: Recipe, registry: Registry, *, cli_presets=(), sets=(),
            preset_search: list[pathlib.Path] = (), cwd: pathlib.Path | None = None) -> Resolved:
    cwd = cwd or pathlib.Path.cwd()
    file = recipe.file
    search = [recipe.folder / "presets", *preset_search]
    recipe_presets = [load_preset(n, search, recipe.folder, registry, file=file,
                                  line=recipe.presets_line) for n in recipe.presets]
    cli = [load_preset(n, search, cwd, registry, file=file, field=f"--preset {n}")
           for n in cli_presets]
    overrides = [parse_set(s) if isinstance(s, str) else s for s in sets]

    for ov in overrides:
        if ov.node not in recipe.nodes:
            raise OverrideError(f"no node '{ov.node[:40]}' in the recipe"
                                + did_you_mean(ov.node, recipe.nodes), file=file,
                                node=ov.node[:40], field=f"--set {quote(ov.text)}")

    values: dict[str, dict] = {}
    sources: dict[str, dict] = {}
    dead: list[str] = []  # presets whose every value for a node is overridden above them
    for nid, entry in recipe.nodes.items():
        try:
            spec = registry.get(entry.type)
        except UnknownNodeTypeError as exc:
            raise exc.located(file=file, line=entry.line, node=nid, field="type")
        v: dict = {}
        src: dict = {}
        for p in spec.params:
            v[p.name] = p.default
            src[p.name] = "default"
        def preset_layers(presets):
            return [(pr.params.get(entry.type, {}), f"preset {pr.name}", pr.path.parent)
                    for pr in presets]

        # (values, where they came from, folder their relative paths start from), lowest first
        layers = (preset_layers(recipe_presets) + [(entry.params, "recipe", recipe.folder)]
                  + preset_layers(cli)
                  + [({ov.param: ov.value for ov in overrides if ov.node == nid}, "--set", cwd)])
        winner: dict = {}  # param -> index of the layer whose value it keeps
        for index, (params, label, base) in enumerate(layers):
            for pname, value in params.items():
                decl = spec.param(pname)
                where = dict(file=file, node=nid, field=f"params.{pname}",
                             line=entry.param_lines.get(pname, entry.line))
                if label == "--set":
                    where = dict(file=file, node=nid, field=f"--set {nid}.{pname}")
                if decl is None:
                    cls = OverrideError if label == "--set" else ParamError
                    raise cls(f"node type '{entry.type}' has no param '{pname}'"
                              + did_you_mean(pname, [p.name for p in spec.params]), **where)
                try:
                    value = decl.check(value)
                except ParamError as exc:
                    raise exc.located(**where)
                if decl.kind == "path":
                    value = _absolute(value, base)
                v[pname] = value
                src[pname] = label
                winner[pname] = index
        for index, (params, label, _) in enumerate(layers):
            if label.startswith("preset ") and params and not any(
                    winner.get(p) == index for p in params):
                names = ", ".join(sorted(params))
                by = sorted({src[p] if src[p] != "recipe" else "the recipe's params"
                             for p in params})
                dead.append(f"{label} changes nothing on node '{nid}' ({entry.type}): "
                            f"{names} {'is' if len(params) == 1 else 'are'} overridden by "
                            f"{' and '.join(by)}")
        for p in spec.params:
            if p.required and v[p.name] is None:
                raise ParamError(f"required param '{p.name}' is not set", file=file, node=nid,
                                 field=f"params.{p.name}", line=entry.line)
        values[nid] = v
        sources[nid] = src
    used = {entry.type for entry in recipe.nodes.values()}
    warnings = []
    for pr in recipe_presets + cli:
        missing = sorted(t for t in pr.params if t not in used)
        if missing:
            what = "nothing here" if len(missing) == len(pr.params) else "only part of it"
            warnings.append(f"preset '{pr.name}' sets {', '.join(missing)}, which this recipe "
                            f"does not use ({what} applies)")
    warnings.extend(dead)
    expand_references(values, {nid: {p.name: p.kind for p in registry.get(e.type).params}
                               for nid, e in recipe.nodes.items()}, file=file)
    return Resolved(values=values, sources=sources, presets=recipe_presets + cli,
                    warnings=warnings)

