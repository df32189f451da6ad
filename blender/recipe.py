"""The add-on's recipe, the ``relief`` command lines, and finding the ``relief`` executable.

The built-in recipe (:func:`recipe_text`) is ``graphs/from_model.yaml``'s chain with the node
ids the controls name (:mod:`.controls`): ``render_mesh`` (model) -> ``bilateral_split`` ->
``tune_detail`` -> ``compose`` -> ``gradient`` -> ``solve`` -> ``mesh`` (solid), cut as a whole
plate (``crop: plate``) so that the solid is exactly ``width_mm`` wide, with two outputs: the
solid (``relief.stl``) and the height field (``height.exr``). It is written into the run's
temporary folder with the exported model beside it as ``mesh.ply``, so a run writes nothing
anywhere else (docs/blender.md). A recipe of the user's own is run where it is, and works when it
has the same node ids (``graphs/from_model.yaml`` has).

:func:`read_params` reads the params back from a recipe the studio saved (the one
:func:`recipe_text` wrote, with values replaced where they stand: docs/studio.md), without a
YAML library (Blender's Python has none): block mappings and one-line flow mappings of scalars.

Pure Python (no ``bpy``).
"""

from __future__ import annotations

import json
import os
import re
import shutil

from . import controls

RECIPE_NAME = "blender"
MESH_FILE = "mesh.ply"
SOLID_OUTPUT = "relief.stl"
HEIGHT_OUTPUT = "height.exr"
REPORT_FILE = "report.json"

# (id, type, inputs, fixed params): the controls' params are added from their defaults
_NODES = (
    ("model", "render_mesh", "", {"path": MESH_FILE, "up": "z", "yaw": 0.0, "pitch": 0.0,
                                  "roll": 0.0, "margin": 0.05, "smooth": True}),
    ("split", "bilateral_split", "{normals: model.normals}", {"sigma_s": 0.9}),
    ("boost", "tune_detail", "{detail: split.detail}", {}),
    ("merged", "compose", "{detail: boost, base: split.base}", {}),
    ("grad", "gradient", "{normals: merged}", {}),
    ("relief", "solve", "{gradient: grad, mask: model.mask}", {"boundary": "zero"}),
    ("solid", "mesh", "{height: relief, mask: model.mask}", {"base_mm": 2.0, "crop": "plate"}),
)


def recipe_text(values: dict | None = None, view: dict | None = None) -> str:
    """The built-in recipe as YAML; ``values`` (by control name) and ``view`` (up, yaw, pitch,
    roll) replace the defaults. Block style, one param a line, so that the studio saves each
    value where it stands."""
    vals = controls.defaults()
    vals.update(values or {})
    lines = ["# The model of a Blender object, seen as in the 3D view, made a relief on a plate",
             "# (written by the reliefgraph Blender add-on; see docs/blender.md).",
             "version: 1", f"name: {RECIPE_NAME}",
             "description: a Blender object seen as in its 3D view, made a relief on a plate",
             "nodes:"]
    for node_id, node_type, inputs, fixed in _NODES:
        params = dict(fixed)
        if node_id == controls.VIEW_NODE and view:
            params.update({k: view[k] for k in controls.VIEW_PARAMS if k in view})
        for c in controls.CONTROLS:
            if c.node == node_id:
                params[c.param] = vals[c.name]
        lines += [f"  {node_id}:", f"    type: {node_type}"]
        if inputs:
            lines.append(f"    in: {inputs}")
        if params:
            lines.append("    params:")
            lines += [f"      {k}: {controls.yaml_scalar(v)}" for k, v in params.items()]
    lines += ["outputs:", f"  {SOLID_OUTPUT}: solid", f"  {HEIGHT_OUTPUT}: relief", ""]
    return "\n".join(lines)


def run_sets(values: dict, view: dict, mesh: str) -> list:
    """The ``ID.PARAM=VALUE`` overrides of a run: every control, the view and the model's
    path (VALUE is YAML)."""
    sets = controls.sets(values)
    sets += [f"{controls.VIEW_NODE}.{k}={controls.yaml_scalar(view[k])}"
             for k in controls.VIEW_PARAMS]
    return sets + [f"{controls.VIEW_NODE}.{controls.MESH_PARAM}={json.dumps(mesh)}"]


def run_args(relief: str, recipe: str, out: str, values: dict, view: dict, mesh: str) -> list:
    """The ``relief run`` command line: :func:`run_sets` as ``--set``, the output folder and
    the report inside it."""
    args = [relief, "run", recipe]
    for s in run_sets(values, view, mesh):
        args += ["--set", s]
    return args + ["--out", out, "--report", os.path.join(out, REPORT_FILE)]


def studio_args(relief: str, recipe: str, out: str) -> list:
    """The ``relief studio`` command line: any free port, no browser of its own (the add-on
    opens the printed URL), exports into the session's folder."""
    return [relief, "studio", recipe, "--port", "0", "--no-browser", "--out", out]


URL_LINE = re.compile(r"\bopen (http://\S+)")


def studio_url(line: str) -> str | None:
    """The URL in the line ``relief studio`` prints (``  open http://...?token=...``)."""
    m = URL_LINE.search(line)
    return m.group(1) if m else None


# -- finding relief ----------------------------------------------------------------------------

def _venv_relief(folder: str) -> str | None:
    for sub in (("bin", "relief"), ("Scripts", "relief.exe")):
        path = os.path.join(folder, ".venv", *sub)
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    return None


def find_relief(preference: str = "", starts=(), which=shutil.which) -> str | None:
    """The ``relief`` executable: the add-on preference when set, else ``relief`` on ``PATH``,
    else ``.venv/bin/relief`` in each folder of ``starts`` (the recipe's, the blend file's) or
    one of its parents. None when there is none."""
    if preference:
        path = os.path.abspath(os.path.expanduser(preference))
        return path if os.path.isfile(path) else None
    found = which("relief")
    if found:
        return found
    for start in starts:
        if not start:
            continue
        folder = os.path.abspath(start if os.path.isdir(start) else os.path.dirname(start))
        while True:
            path = _venv_relief(folder)
            if path:
                return path
            parent = os.path.dirname(folder)
            if parent == folder:
                break
            folder = parent
    return None


# -- reading params back -----------------------------------------------------------------------

_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _scalar(text: str):
    text = text.strip()
    if not text:
        return None
    if text[0] in "\"'":
        try:
            return json.loads(text) if text[0] == '"' else text[1:-1].replace("''", "'")
        except ValueError:
            return text
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("null", "~"):
        return None
    if _NUMBER.match(text):
        return float(text) if any(ch in text for ch in ".eE") else int(text)
    return text


def _strip_comment(line: str) -> str:
    out, quote = [], None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1] in " \t"):
            break
        out.append(ch)
    return "".join(out).rstrip()


def _top_commas(text: str):
    """The positions of the commas outside brackets and quotes, and the bracket depth at the
    end of ``text``."""
    commas, depth, quote = [], 0, None
    for i, ch in enumerate(text):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            commas.append(i)
    return commas, depth


def _depth_change(text: str) -> int:
    return _top_commas(text)[1]


def _split_top(text: str) -> list:
    """``text`` split at the commas outside brackets and quotes."""
    cuts = [-1] + _top_commas(text)[0] + [len(text)]
    return [text[a + 1:b] for a, b in zip(cuts, cuts[1:])]


def _flow(text: str) -> dict:
    """The scalar items of a flow mapping ``{a: 1, b: [2, 3]}`` (here: ``{"a": 1}``)."""
    out = {}
    for part in _split_top(text.strip()[1:-1]):
        key, sep, value = part.partition(":")
        if sep and not value.strip().startswith(("[", "{")):
            out[key.strip()] = _scalar(value)
    return out


def _logical_lines(text: str):
    """The lines of ``text`` without comments, a flow collection spread over several lines
    joined into one."""
    pending = None
    for raw in text.splitlines():
        line = _strip_comment(raw)
        if pending is not None:
            pending += " " + line.strip()
            if _depth_change(pending) <= 0:
                yield pending
                pending = None
            continue
        if _depth_change(line) > 0:
            pending = line
            continue
        yield line
    if pending is not None:
        yield pending


def read_params(text: str) -> dict:
    """``{node id: {param: value}}`` of a recipe's ``nodes:`` (scalar values only)."""
    nodes: dict = {}
    section = node = None
    in_params = False
    params_indent = None
    for line in _logical_lines(text):
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip(" "))
        key, sep, value = line.strip().partition(":")
        if indent == 0:
            section, node, in_params = key, None, False
            continue
        if section != "nodes" or not sep:
            continue
        if node is None or indent <= node[1]:
            node = (key, indent)
            nodes.setdefault(key, {})
            in_params = False
            if value.strip().startswith("{"):  # a whole node in flow style
                m = re.search(r"params:\s*(\{[^{}]*\})", value)
                if m:
                    nodes[key].update(_flow(m.group(1)))
            continue
        if key == "params" and indent > node[1]:
            if value.strip().startswith("{"):
                nodes[node[0]].update(_flow(value))
                in_params = False
            else:
                in_params, params_indent = True, indent
            continue
        if in_params and indent > params_indent:
            nodes[node[0]][key] = _scalar(value)
        elif indent <= (params_indent or 0):
            in_params = False
    return nodes


def control_values(params: dict) -> dict:
    """The controls' values (by control name) found in ``read_params``'s result."""
    out = {}
    for c in controls.CONTROLS:
        value = params.get(c.node, {}).get(c.param)
        if value is None:
            continue
        if c.kind == "int" and isinstance(value, (int, float)) and not isinstance(value, bool):
            out[c.name] = int(value)
        elif c.kind == "float" and isinstance(value, (int, float)) \
                and not isinstance(value, bool):
            out[c.name] = float(value)
        elif c.kind == "choice" and value in c.choices:
            out[c.name] = value
    return out

