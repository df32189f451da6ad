"""The Blender extension's pure parts against the engine (run with the project's .venv).

- the view math (blender/view.py) against render_mesh's own rotation;
- the controls and presets (blender/controls.py) against ``relief nodes --json`` and
  graphs/presets/;
- the built-in recipe (blender/recipe.py) is valid, has from_model.yaml's node ids, and its
  params are read back after the studio's save;
- finding ``relief``, the background run (progress, one-line errors, Cancel ending the
  process group);
- the manifest and the zip ``make blender-extension`` builds, by the rules of Blender's
  ``extension validate``.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import re
import shutil
import subprocess
import sys
import time
import tomllib
import zipfile

import numpy as np
import pytest
import yaml

from blender import controls, engine, recipe, view
from nodes.render_mesh import view_rotation

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _rotation(q) -> np.ndarray:
    return np.array(view.quaternion_matrix(q)).T  # world -> view


def _euler_quaternion(x_deg, y_deg, z_deg):
    """Blender's Euler XYZ (R = Rz @ Ry @ Rx) as a quaternion (w, x, y, z)."""
    qx = (math.cos(math.radians(x_deg) / 2), math.sin(math.radians(x_deg) / 2), 0.0, 0.0)
    qy = (math.cos(math.radians(y_deg) / 2), 0.0, math.sin(math.radians(y_deg) / 2), 0.0)
    qz = (math.cos(math.radians(z_deg) / 2), 0.0, 0.0, math.sin(math.radians(z_deg) / 2))
    return view._qmul(view._qmul(qz, qy), qx)


# Blender's numpad views (view_rotation = Euler XYZ in degrees) and the params that show them
NAMED_VIEWS = {
    "front (1)": ((90, 0, 0), {"yaw": 0.0, "pitch": 0.0, "roll": 0.0}),
    "back (ctrl 1)": ((90, 0, 180), {"yaw": 180.0, "pitch": 0.0, "roll": 0.0}),
    "right (3)": ((90, 0, 90), {"yaw": -90.0, "pitch": 0.0, "roll": 0.0}),
    "left (ctrl 3)": ((90, 0, -90), {"yaw": 90.0, "pitch": 0.0, "roll": 0.0}),
    "top (7)": ((0, 0, 0), {"yaw": 0.0, "pitch": 90.0, "roll": 0.0}),
    "bottom (ctrl 7)": ((180, 0, 0), {"yaw": 0.0, "pitch": -90.0, "roll": 0.0}),
    "front orbited 30 to the right": ((90, 0, 30), {"yaw": -30.0, "pitch": 0.0, "roll": 0.0}),
    "front raised 30": ((60, 0, 0), {"yaw": 0.0, "pitch": 30.0, "roll": 0.0}),
    "front rolled 20": ((90, 20, 0), {"yaw": 0.0, "pitch": 0.0, "roll": 20.0}),
}


@pytest.mark.parametrize("name", sorted(NAMED_VIEWS))
def test_blenders_named_views_give_the_expected_params(name):
    euler, expected = NAMED_VIEWS[name]
    q = _euler_quaternion(*euler)
    params = view.view_params(q)
    assert params == {"up": "z", **expected}
    np.testing.assert_allclose(view_rotation(**params), _rotation(q), atol=1e-6)


def test_the_params_reproduce_any_view_with_render_meshs_rotation():
    rng = np.random.default_rng(7)
    quats = list(rng.normal(size=(3000, 4)))
    # near the poles, where yaw and roll turn about one axis
    quats += [_euler_quaternion(a, b, c) for a in (0, 180, 0.001, 179.999)
              for b in (0, 33, -120) for c in (0, 45, -170)]
    for q in quats:
        params = view.view_params(q)
        assert params["up"] == "z"
        assert -90 <= params["pitch"] <= 90
        assert all(-180 < params[k] <= 180 for k in ("yaw", "roll"))
        np.testing.assert_allclose(view_rotation(**params), _rotation(q), atol=1e-5)


def test_a_quaternion_and_its_negative_are_one_view():
    q = (0.3, -0.5, 0.7, 0.2)
    assert view.view_params(q) == view.view_params(tuple(-t for t in q))


def test_orbit_gives_its_angles():
    for yaw, pitch in ((0, 0), (30, 0), (-135, 20), (90, -45), (10, 90)):
        params = view.view_params(view.orbit(yaw, pitch))
        if abs(pitch) == 90:
            assert params["pitch"] == pitch
        else:
            assert params == {"up": "z", "yaw": float(yaw), "pitch": float(pitch),
                              "roll": 0.0}


def test_a_zero_quaternion_is_refused():
    with pytest.raises(ValueError):
        view.view_params((0, 0, 0, 0))


# -- controls ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def declared() -> dict:
    out = subprocess.run([sys.executable, str(ROOT / "cli.py"), "nodes", "--json"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out)


def _bounds(text: str) -> dict:
    out = {}
    for part in text.split(", "):
        op, number = part.split(" ")
        out[{">=": "ge", ">": "gt", "<=": "le", "<": "lt"}[op]] = float(number)
    return out


def test_the_controls_are_the_declared_params(declared):
    nodes = yaml.safe_load(recipe.recipe_text())["nodes"]
    names = {c.name for c in controls.CONTROLS}
    assert names == {"sigma_c", "beta", "gamma", "alpha", "lambda_", "size", "width_mm",
                     "depth_mm", "style", "plate", "simplify_mm"}
    for c in controls.CONTROLS:
        assert nodes[c.node]["type"] == c.node_type, c.name
        p = declared[c.node_type]["params"][c.param]
        assert p["kind"] == c.kind and p["doc"] == c.doc, c.name
        assert nodes[c.node]["params"][c.param] == c.default, c.name
        if c.kind == "choice":
            assert tuple(p["choices"]) == c.choices and c.default in c.choices, c.name
            continue
        bounds = _bounds(p["range"])
        assert {k: bounds.get(k) for k in ("ge", "gt", "le")} == \
            {"ge": c.ge, "gt": c.gt, "le": c.le}, c.name
        assert "lt" not in bounds
        assert c.low >= bounds.get("ge", bounds.get("gt", -math.inf))
        if "gt" in bounds:
            assert c.low > bounds["gt"]
        assert c.low <= c.default <= c.le, c.name
        if c.soft:
            assert c.low <= c.soft[0] < c.soft[1] <= c.le, c.name


def test_the_presets_are_graphs_presets(declared):
    by_param = {(c.node_type, c.param): c.name for c in controls.CONTROLS}
    for path in sorted((ROOT / "graphs" / "presets").glob("*.yaml")):
        data = yaml.safe_load(path.read_text())
        sets = {(t, p): v for t, ps in data["params"].items() for p, v in ps.items()}
        if all(k in by_param for k in sets):
            assert path.stem in controls.PRESETS, path.stem
            doc, values = controls.PRESETS[path.stem]
            assert doc == data["description"]
            assert values == {by_param[k]: v for k, v in sets.items()}
        else:
            assert path.stem not in controls.PRESETS, path.stem


def test_float_properties_are_passed_as_their_short_decimals():
    f32 = float(np.float32(0.05))
    assert f32 != 0.05 and controls.shortest_float32(f32) == 0.05
    assert controls.shortest_float32(float(np.float32(100.0))) == 100.0
    for x in np.random.default_rng(1).uniform(-1e5, 1e5, 500).astype(np.float32):
        s = controls.shortest_float32(float(x))
        assert np.float32(s) == x
    assert controls.yaml_scalar(f32) == "0.05" and controls.yaml_scalar(3.0) == "3.0"
    assert controls.yaml_scalar(512) == "512" and controls.yaml_scalar(True) == "true"
    assert controls.yaml_scalar(1e-7) == "1.0e-07"
    assert yaml.safe_load(controls.yaml_scalar(1e-7)) == 1e-7


# -- the recipe --------------------------------------------------------------------------------

def test_the_builtin_recipe_is_valid_with_from_models_ids(tmp_path):
    shutil.copy(ROOT / "graphs" / "data" / "pawn.ply", tmp_path / recipe.MESH_FILE)
    (tmp_path / "recipe.yaml").write_text(recipe.recipe_text())
    args = recipe.run_args(sys.executable, str(tmp_path / "recipe.yaml"), str(tmp_path / "out"),
                           controls.defaults(), view.view_params(view.FRONT),
                           str(tmp_path / recipe.MESH_FILE))
    args[1:1] = [str(ROOT / "cli.py")]
    args[args.index("run")] = "validate"
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("ok:") and "2 outputs" in proc.stdout
    from_model = yaml.safe_load((ROOT / "graphs" / "from_model.yaml").read_text())["nodes"]
    for c in controls.CONTROLS:
        assert from_model[c.node]["type"] == c.node_type, c.name
    assert from_model[controls.VIEW_NODE]["type"] == "render_mesh"


def test_run_args_set_every_control_the_view_and_the_model():
    values = dict(controls.defaults(), lambda_=float(np.float32(0.3)), size=128)
    args = recipe.run_args("relief", "r.yaml", "/tmp/o", values,
                           {"up": "z", "yaw": -30.0, "pitch": 0.0, "roll": 0.0}, "/tmp/m m.ply")
    sets = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    assert "relief.lambda=0.3" in sets and "model.size=128" in sets
    assert "model.yaw=-30.0" in sets and "model.up=z" in sets
    assert 'model.path="/tmp/m m.ply"' in sets
    assert len(sets) == len(controls.CONTROLS) + 5
    assert args[:3] == ["relief", "run", "r.yaml"]
    assert args[-4:] == ["--out", "/tmp/o", "--report", os.path.join("/tmp/o", "report.json")]


def _scalars(data: dict) -> dict:
    """Numbers, booleans and one-line words: what a control can be."""
    return {nid: {k: v for k, v in (entry.get("params") or {}).items()
                  if isinstance(v, (int, float, bool))
                  or (isinstance(v, str) and re.fullmatch(r"[\w./ -]*", v))}
            for nid, entry in (data.get("nodes") or {}).items()}


@pytest.mark.parametrize("path", sorted((ROOT / "graphs").glob("*.yaml")), ids=lambda p: p.stem)
def test_read_params_reads_the_scalars_yaml_reads(path):
    text = path.read_text()
    found = recipe.read_params(text)
    for nid, params in _scalars(yaml.safe_load(text)).items():
        got = {k: v for k, v in found.get(nid, {}).items() if k in params}
        assert got == params, nid


def test_what_the_studio_saves_is_read_back():
    from studio.recipe_edit import edit_values

    text = recipe.recipe_text(dict(controls.defaults(), size=256), view.view_params(view.TOP))
    assert recipe.control_values(recipe.read_params(text))["size"] == 256
    saved = edit_values(text, {("relief", "lambda"): 0.7, ("boost", "gamma"): 1.5,
                               ("solid", "style"): "sunken", ("model", "size"): 300,
                               ("solid", "rim_mm"): 2.0})
    values = recipe.control_values(recipe.read_params(saved))
    assert values == dict(controls.defaults(), lambda_=0.7, gamma=1.5, style="sunken",
                          size=300)
    assert recipe.read_params(saved)["solid"]["rim_mm"] == 2.0
    assert recipe.read_params(saved) == _scalars(yaml.safe_load(saved))


def test_studio_url_is_read_from_its_line():
    line = "  open http://127.0.0.1:40123/?token=abc-DEF_12"
    assert recipe.studio_url(line) == "http://127.0.0.1:40123/?token=abc-DEF_12"
    assert recipe.studio_url("relief studio: recipe.yaml") is None


def _executable(path: pathlib.Path) -> pathlib.Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n")
    path.chmod(0o755)
    return path


def test_relief_is_found_by_preference_then_path_then_a_venv_above(tmp_path):
    pref = _executable(tmp_path / "opt" / "relief")
    venv = _executable(tmp_path / "project" / ".venv" / "bin" / "relief")
    deep = tmp_path / "project" / "graphs" / "sub"
    deep.mkdir(parents=True)
    on_path = str(tmp_path / "bin" / "relief")
    assert recipe.find_relief(str(pref), [deep], which=lambda _: on_path) == str(pref)
    assert recipe.find_relief(str(tmp_path / "missing"), [deep]) is None
    assert recipe.find_relief("", [deep], which=lambda _: on_path) == on_path
    assert recipe.find_relief("", [deep / "r.yaml"], which=lambda _: None) == str(venv)
    assert recipe.find_relief("", ["", deep], which=lambda _: None) == str(venv)
    assert recipe.find_relief("", [tmp_path / "opt"], which=lambda _: None) is None


# -- running -----------------------------------------------------------------------------------

def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.skipif(os.name != "posix", reason="process groups and a pseudo-terminal")
def test_a_run_shows_its_node_and_cancel_ends_its_group(tmp_path):
    child = tmp_path / "child.pid"
    script = (f"sleep 60 & echo $! > {child}; "
              "printf '\\r\\033[K  split (bilateral_split) ...' >&2; sleep 60")
    run = engine.Run(["sh", "-c", script], cwd=str(tmp_path),
                     report_path=str(tmp_path / "report.json"), nodes=7)
    deadline = time.time() + 20
    while run.node is None and time.time() < deadline:
        assert not run.poll()
        time.sleep(0.05)
    assert run.node == ("split", "bilateral_split")
    assert run.status().startswith("Relief: split (bilateral_split) 1/7")
    grandchild = int(child.read_text())
    assert _alive(grandchild)
    run.cancel()
    assert run.error == "cancelled" and run.returncode is not None
    deadline = time.time() + 10
    while (_alive(grandchild) or _group_alive(run.pid)) and time.time() < deadline:
        time.sleep(0.05)  # an ended child of the group is reaped by init
    assert not _alive(grandchild) and not _group_alive(run.pid)


def test_a_failed_run_gives_its_one_error_line(tmp_path):
    script = "printf 'warning: w\\nerror: r.yaml: node relief: bad lambda\\n' >&2; exit 2"
    run = engine.Run(["sh", "-c", script], cwd=str(tmp_path),
                     report_path=str(tmp_path / "report.json"))
    run.wait()
    assert run.error == "error: r.yaml: node relief: bad lambda"
    assert engine.last_error_line("x\r\x1b[Kinternal error: boom\n") == "internal error: boom"


def test_the_real_engine_reports_a_bad_recipe_in_one_line(tmp_path):
    (tmp_path / "bad.yaml").write_text("version: 1\nnodes:\n  a: {type: no_such_node}\n")
    relief = ROOT / ".venv" / "bin" / "relief"
    if not relief.exists():
        pytest.skip(".venv/bin/relief is absent")
    run = engine.Run([str(relief), "run", str(tmp_path / "bad.yaml"), "--out",
                      str(tmp_path / "o"), "--report", str(tmp_path / "o" / "report.json")],
                     cwd=str(tmp_path), report_path=str(tmp_path / "o" / "report.json"))
    run.wait()
    assert run.error.startswith("error:") and "no_such_node" in run.error
    assert "\n" not in run.error and "Traceback" not in run.error


# -- manifest and zip --------------------------------------------------------------------------

SEMVER = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)"
                    r"(?:-[0-9A-Za-z-]+(?:\.[0-9A-Za-z-]+)*)?(?:\+[0-9A-Za-z-]+(?:\.[0-9A-Za-z-]+)*)?$")
# the add-on tags of Blender 4.2's extensions platform
ADDON_TAGS = {"3D View", "Add Curve", "Add Mesh", "Animation", "Bake", "Camera", "Compositing",
              "Development", "Game Engine", "Geometry Nodes", "Grease Pencil", "Import-Export",
              "Lighting", "Material", "Mesh", "Modeling", "Node", "Object", "Paint", "Physics",
              "Pipeline", "Render", "Rigging", "Scene", "Sculpt", "Sequencer", "System",
              "Text Editor", "Tracking", "User Interface", "UV"}
REQUIRED = {"schema_version": str, "id": str, "version": str, "name": str, "tagline": str,
            "maintainer": str, "type": str, "license": list, "blender_version_min": str}


def _terse(text: str) -> str | None:
    """Blender's rule for a tagline or a permission's reason (None when it passes)."""
    if not text or text != text.strip() or len(text) > 64:
        return "empty, padded or longer than 64 characters"
    if re.search(r"[\x00-\x1f\x7f-\x9f]", text):
        return "control characters"
    if not (text[-1].isalnum() or text[-1] in ")]}"):
        return "ends with punctuation"
    return None


def manifest_errors(data: dict) -> list[str]:
    """The checks of Blender's ``extension validate`` (strict) on a manifest."""
    errors = [f"missing {k}" for k in REQUIRED if k not in data]
    errors += [f"{k} is not a {t.__name__}" for k, t in REQUIRED.items()
               if k in data and not isinstance(data[k], t)]
    if errors:
        return errors
    pkg = data["id"]
    if not pkg.isidentifier() or "__" in pkg or pkg.startswith("_") or pkg.endswith("_"):
        errors.append(f"id {pkg!r}")
    for key in ("schema_version", "version"):
        if not SEMVER.match(data[key]):
            errors.append(f"{key} {data[key]!r} is not a semantic version")
    if data["type"] != "add-on":
        errors.append("type")
    for key in ("name", "maintainer"):
        if not data[key].strip() or re.search(r"[\x00-\x1f\x7f-\x9f]", data[key]):
            errors.append(key)
    if (e := _terse(data["tagline"])) is not None:
        errors.append(f"tagline: {e}")
    if not data["license"] or not all(isinstance(x, str) and x.startswith("SPDX:")
                                      for x in data["license"]):
        errors.append("license")
    for key in ("blender_version_min", "blender_version_max"):
        if key in data and not re.fullmatch(r"\d+\.\d+\.\d+", data[key]):
            errors.append(f"{key} {data[key]!r} is not three numbers")
    perms = data.get("permissions", {})
    if not isinstance(perms, dict):
        errors.append("permissions is not a table")
    else:
        for key, reason in perms.items():
            if key not in {"files", "network", "clipboard", "camera", "microphone"}:
                errors.append(f"permission {key}")
            elif not isinstance(reason, str) or (e := _terse(reason)) is not None:
                errors.append(f"permission {key}: {e}")
    for tag in data.get("tags", []):
        if tag not in ADDON_TAGS:
            errors.append(f"tag {tag!r}")
    known = set(REQUIRED) | {"blender_version_max", "website", "copyright", "permissions",
                             "tags", "platforms", "wheels", "build"}
    errors += [f"unknown key {k}" for k in data if k not in known]
    return errors


def test_the_check_finds_what_blender_refuses():
    good = tomllib.loads((ROOT / "blender" / "blender_manifest.toml").read_text())
    assert manifest_errors(good) == []
    for change in ({"id": "relief__graph"}, {"id": "_relief"}, {"version": "1.0"},
                   {"blender_version_min": "4.2"}, {"tagline": "Reliefs."},
                   {"permissions": {"files": ""}}, {"permissions": {"disk": "Reads files"}},
                   {"license": []}, {"type": "addon"}, {"tags": ["Reliefs"]}):
        assert manifest_errors({**good, **change}), change
    assert manifest_errors({k: v for k, v in good.items() if k != "maintainer"})


def test_the_manifest(tmp_path):
    data = tomllib.loads((ROOT / "blender" / "blender_manifest.toml").read_text())
    assert manifest_errors(data) == []
    assert data["id"] == "reliefgraph" and data["type"] == "add-on"
    assert data["blender_version_min"] == "4.2.0"
    assert tuple(map(int, data["blender_version_min"].split("."))) >= (4, 2, 0)
    assert set(data["permissions"]) == {"files"}, "files only: no network"


@pytest.mark.skipif(shutil.which("make") is None, reason="make is absent")
def test_make_blender_extension_builds_the_installable_zip(tmp_path):
    dest = tmp_path / "reliefgraph.zip"
    subprocess.run(["make", "-s", "blender-extension", f"BLENDER_ZIP={dest}"], cwd=ROOT,
                   check=True, capture_output=True)
    src = ROOT / "blender"
    expected = sorted(p.relative_to(src).as_posix() for p in src.rglob("*")
                      if p.is_file() and "__pycache__" not in p.parts
                      and not any(part.startswith(".") for part in p.relative_to(src).parts))
    with zipfile.ZipFile(dest) as z:
        names = z.namelist()
        assert sorted(names) == expected
        assert "blender_manifest.toml" in names and "__init__.py" in names
        for name in names:
            assert not name.startswith(("/", "..")) and "__pycache__" not in name
            assert not any(part.startswith(".") for part in name.split("/"))
            assert not name.endswith((".pyc", ".zip"))
            assert z.read(name) == (src / name).read_bytes()
        assert manifest_errors(tomllib.loads(z.read("blender_manifest.toml").decode())) == []
