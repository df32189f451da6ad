"""The extension in a headless Blender (the bpy module, in .venv-blender), driving the
project's .venv/bin/relief.

The built zip is installed the way a user installs it (Preferences > Get Extensions > Install
from Disk runs ``extensions.package_install_files``), Suzanne is added, and ``relief.make`` runs
with an explicit view (the bpy module has no 3D view on screen). Sizes are 128 px to keep the
runs short.
"""

from __future__ import annotations

import glob
import hashlib
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time
import types
import urllib.request

import pytest

bpy = pytest.importorskip("bpy")
import bmesh  # noqa: E402
from mathutils import Euler  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
RELIEF = ROOT / ".venv" / "bin" / "relief"
PKG = "bl_ext.user_default.reliefgraph"
SIZE = 128


def _zip() -> str:
    path = os.environ.get("RELIEF_BLENDER_ZIP")
    if path:
        return str(ROOT / path) if not os.path.isabs(path) else path
    found = sorted(glob.glob(str(ROOT / "dist" / "reliefgraph-*.zip")))
    if not found:
        pytest.skip("no built extension: run make blender-extension")
    return found[-1]


@pytest.fixture(scope="module")
def addon():
    if not RELIEF.exists():
        pytest.skip(".venv/bin/relief is absent (make installs it)")
    result = bpy.ops.extensions.package_install_files(filepath=_zip(), repo="user_default")
    assert result == {"FINISHED"}
    assert PKG in bpy.context.preferences.addons
    prefs = bpy.context.preferences.addons[PKG].preferences
    prefs.relief_path = str(RELIEF)
    modules = {name: sys.modules[f"{PKG}.{name}"]
               for name in ("controls", "view", "recipe", "operators", "meshes")}
    yield modules
    modules["operators"].stop_studio()


@pytest.fixture
def scene(addon):
    """Suzanne alone in the scene, the controls at their defaults but 128 px."""
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for block in (bpy.data.meshes, bpy.data.images):
        for item in list(block):
            if item.users == 0:
                block.remove(item)
    sc = bpy.context.scene
    sc.unit_settings.scale_length = 1.0
    settings = sc.relief
    for c in addon["controls"].CONTROLS:
        setattr(settings, c.name, c.default)
    settings.recipe = ""
    settings.preset = "NONE"
    settings.size = SIZE
    bpy.ops.mesh.primitive_monkey_add()
    return sc


def _front():
    return tuple(Euler((math.radians(90), 0, 0)).to_quaternion())


def _make(**kw):
    kw.setdefault("view_quaternion", _front())
    return bpy.ops.relief.make(wait=True, **kw)


def _report(obj) -> dict:
    return json.loads(obj["relief_report"])


def _snapshot() -> dict:
    return {"objects": sorted((o.name, o.data.name if o.data else None, tuple(o.location))
                              for o in bpy.data.objects),
            "meshes": sorted((m.name, len(m.vertices)) for m in bpy.data.meshes),
            "images": sorted(i.name for i in bpy.data.images)}


def _manifold(mesh) -> bool:
    bm = bmesh.new()
    try:
        bm.from_mesh(mesh)
        return len(bm.edges) > 0 and all(len(e.link_faces) == 2 for e in bm.edges)
    finally:
        bm.free()


def _leftovers() -> set:
    return set(glob.glob(os.path.join(tempfile.gettempdir(), "relief-blender-*")))


def test_the_zip_installs_as_a_user_installs_it(addon):
    assert hasattr(bpy.ops.relief, "make") and hasattr(bpy.ops.relief, "cancel")
    assert hasattr(bpy.ops.relief, "studio")
    assert "VIEW3D_PT_relief" in dir(bpy.types)
    assert bpy.types.VIEW3D_PT_relief.bl_category == "Relief"
    props = bpy.types.Scene.bl_rna.properties["relief"].fixed_type.bl_rna.properties
    for name in ("recipe", "preset", "sigma_c", "beta", "gamma", "alpha", "lambda_", "size",
                 "width_mm", "depth_mm", "style", "plate", "simplify_mm"):
        assert name in props, name
    for c in addon["controls"].CONTROLS:
        p = props[c.name]
        assert p.description == c.doc
        if c.kind == "choice":
            assert [i.identifier for i in p.enum_items] == list(c.choices)
        else:
            assert math.isclose(p.hard_min, c.low, rel_tol=1e-6)
            assert math.isclose(p.hard_max, c.le, rel_tol=1e-6)
    assert "relief_path" in bpy.context.preferences.addons[PKG].preferences.bl_rna.properties


def test_the_panel_draws_the_settings_and_the_buttons(scene, addon):
    drawn = []

    class Layout:  # records what the panel's draw asks for
        def __getattr__(self, name):
            def call(*args, **kw):
                if name in ("prop", "operator"):
                    drawn.append(args[1] if name == "prop" else args[0])
                return self
            return call

    bpy.types.VIEW3D_PT_relief.draw(types.SimpleNamespace(layout=Layout()), bpy.context)
    names = {c.name for c in addon["controls"].CONTROLS}
    assert set(drawn) == names | {"recipe", "preset", "relief.make", "relief.studio"}


def test_a_preset_sets_the_controls_it_names(scene):
    settings = scene.relief
    settings.preset = "flattened"
    assert (settings.alpha, round(settings.lambda_, 6)) == (2.0, 0.3)
    assert settings.beta == 1.0  # not named by the preset: unchanged
    settings.preset = "soften-details"
    assert (settings.beta, settings.gamma, settings.alpha) == (0.5, 2.0, 2.0)


def test_blenders_own_validator_accepts_the_zip(addon):
    cli = pathlib.Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core" / "bl_pkg" / \
        "cli" / "blender_ext.py"
    proc = subprocess.run([sys.executable, str(cli), "validate", _zip()], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "error" not in (proc.stdout + proc.stderr).lower()


def test_an_stl_is_welded_into_a_closed_mesh(addon, tmp_path):
    import numpy as np

    meshes = addon["meshes"]
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = v[f]
    path = tmp_path / "tet.stl"
    path.write_bytes(b" " * 80 + np.uint32(len(f)).tobytes() + rec.tobytes())
    vertices, faces = meshes.read_stl(str(path))
    assert len(vertices) == 4 and np.array_equal(vertices[faces], v[f])
    mesh = meshes.new_mesh("tet", vertices, faces)
    try:
        assert _manifold(mesh) and len(mesh.polygons) == 4
    finally:
        bpy.data.meshes.remove(mesh)
    # the exact two-key grouping (the fallback) agrees with the mixed key's
    corners = v[f].reshape(-1, 3)
    bits = corners.view(np.uint32).astype(np.uint64)
    exact, index = meshes._group(corners, (bits[:, 0] << np.uint64(32)) | bits[:, 1],
                                 bits[:, 2])
    assert len(exact) == 4 and np.array_equal(exact[index], corners)
    wrong, index = meshes._group(corners, np.zeros(len(corners), dtype=np.uint64))
    assert not np.array_equal(wrong[index], corners)  # what the check in read_stl catches
    (tmp_path / "short.stl").write_bytes(path.read_bytes()[:-10])
    with pytest.raises(ValueError):
        meshes.read_stl(str(tmp_path / "short.stl"))


def test_make_relief_brings_a_closed_solid_and_its_height_map(scene, addon):
    before = _leftovers()
    t0 = time.perf_counter()
    assert _make() == {"FINISHED"}
    print(f"make relief at {SIZE} px: {time.perf_counter() - t0:.1f} s")
    obj = bpy.data.objects["Suzanne_relief"]
    assert obj.type == "MESH" and _manifold(obj.data)
    width_mm = scene.relief.width_mm
    assert math.isclose(obj.dimensions.x * 1000.0, width_mm, rel_tol=0.01)
    suzanne = bpy.data.objects["Suzanne"]
    assert obj.location.x > suzanne.location.x + suzanne.dimensions.x / 2  # beside it
    image = bpy.data.images[obj["relief_height"]]
    assert image.size[0] == SIZE and image.size[1] > 0 and image.packed_file is not None
    report = _report(obj)
    assert report["ok"] and set(report["nodes"]) == {"model", "split", "boost", "merged",
                                                     "grad", "relief", "solid"}
    assert obj["relief_recipe"] == "(built-in)"
    params = obj["relief_params"].to_dict()
    assert params["relief.lambda"] == 0.05 and params["model.size"] == SIZE
    assert params["model.up"] == "z" and params["model.yaw"] == 0.0
    assert set(obj["relief_seconds"].keys()) >= set(report["nodes"])
    assert _leftovers() <= before, "the run's folder is removed"


def test_started_from_a_script_a_timer_brings_the_relief_in(scene, addon):
    ops = addon["operators"]
    assert bpy.ops.relief.make(view_quaternion=_front()) == {"FINISHED"}  # returns at once
    assert ops.State.job is not None and "Suzanne_relief" not in bpy.data.objects
    deadline = time.time() + 300
    while ops._poll_timer() is not None and time.time() < deadline:
        time.sleep(0.05)  # what bpy.app.timers does in Blender's event loop
    assert ops.State.job is None and ops.last_result()[0] == "INFO"
    assert _manifold(bpy.data.objects["Suzanne_relief"].data)


def test_one_millimetre_is_one_millimetre_whatever_the_unit_scale(scene):
    scene.unit_settings.scale_length = 0.001  # a Blender unit is a millimetre
    assert _make() == {"FINISHED"}
    obj = bpy.data.objects["Suzanne_relief"]
    assert math.isclose(obj.dimensions.x, scene.relief.width_mm, rel_tol=0.01)
    assert math.isclose(obj.dimensions.x * scene.unit_settings.scale_length * 1000,
                        scene.relief.width_mm, rel_tol=0.01)


def test_a_new_lambda_updates_the_same_object_and_recomputes_only_the_solve_on(scene):
    assert _make() == {"FINISHED"}
    obj = bpy.data.objects["Suzanne_relief"]
    pointer, old_mesh = obj.as_pointer(), obj.data.name
    old_height = _report(obj)["outputs"]["height.exr"]["sha256"]
    obj.location = (5.0, -2.0, 1.0)  # the user moved it
    scene.relief.lambda_ = 0.4321
    t0 = time.perf_counter()
    assert _make() == {"FINISHED"}
    print(f"make relief after a lambda change: {time.perf_counter() - t0:.1f} s")
    assert [o.name for o in bpy.data.objects if o.name.startswith("Suzanne_relief")] == \
        ["Suzanne_relief"]
    obj = bpy.data.objects["Suzanne_relief"]
    assert obj.as_pointer() == pointer and tuple(obj.location) == (5.0, -2.0, 1.0)
    assert obj.data.name == old_mesh and _manifold(obj.data)
    assert len([m for m in bpy.data.meshes if m.name.startswith("Suzanne_relief")]) == 1
    report = _report(obj)
    status = {n: r["status"] for n, r in report["nodes"].items()}
    assert status == {"model": "cached", "split": "cached", "boost": "cached",
                      "merged": "cached", "grad": "cached", "relief": "computed",
                      "solid": "computed"}
    assert report["outputs"]["height.exr"]["sha256"] != old_height
    assert obj["relief_params"]["relief.lambda"] == 0.4321
    assert len([i for i in bpy.data.images if i.name.startswith("Suzanne_relief_height")]) == 1


def _reference(addon, tmp_path, values: dict, view: dict) -> dict:
    """``relief run`` of the add-on's recipe on the same export, with the view given."""
    meshes, recipe = addon["meshes"], addon["recipe"]
    folder = tmp_path / f"ref-{view['yaw']}-{view['pitch']}"
    folder.mkdir()
    src = bpy.data.objects["Suzanne"]
    vertices, faces = meshes.evaluated_triangles(src, bpy.context.evaluated_depsgraph_get())
    meshes.write_ply(str(folder / recipe.MESH_FILE), vertices, faces)
    (folder / "recipe.yaml").write_text(recipe.recipe_text())
    args = [str(RELIEF), "run", str(folder / "recipe.yaml"), "-q"]
    for s in addon["controls"].sets(values):
        args += ["--set", s]
    for k, v in view.items():
        args += ["--set", f"model.{k}={v}"]
    args += ["--set", f"model.path={folder / recipe.MESH_FILE}", "--out", str(folder / "out"),
             "--report", str(folder / "report.json")]
    subprocess.run(args, check=True, cwd=folder, timeout=600)
    return json.loads((folder / "report.json").read_text())


VIEWS = {  # Blender's view rotation (Euler XYZ, degrees) -> what render_mesh should be given
    "front": ((90, 0, 0), {"up": "z", "yaw": 0, "pitch": 0, "roll": 0}),
    "above": ((0, 0, 0), {"up": "z", "yaw": 0, "pitch": 90, "roll": 0}),
    "30 degrees to the right": ((90, 0, 30), {"up": "z", "yaw": -30, "pitch": 0, "roll": 0}),
}


def test_the_view_decides_what_the_relief_shows(scene, addon, tmp_path):
    values = {c.name: getattr(scene.relief, c.name) for c in addon["controls"].CONTROLS}
    values = {k: addon["controls"].shortest_float32(v) if isinstance(v, float) else v
              for k, v in values.items()}
    seen = {}
    for name, (euler, expected) in VIEWS.items():
        q = tuple(Euler(tuple(math.radians(a) for a in euler)).to_quaternion())
        assert _make(view_quaternion=q) == {"FINISHED"}
        obj = bpy.data.objects["Suzanne_relief"]
        mine = _report(obj)["outputs"]
        ref = _reference(addon, tmp_path, values, expected)["outputs"]
        for out in ("relief.stl", "height.exr"):
            assert mine[out]["sha256"] == ref[out]["sha256"], (name, out)
        seen[name] = mine["height.exr"]["sha256"]
        assert {k: obj["relief_params"][f"model.{k}"] for k in expected} == \
            {k: (float(v) if k != "up" else v) for k, v in expected.items()}
    assert len(set(seen.values())) == 3, "three views, three reliefs"


def test_a_broken_recipe_is_one_error_line_and_the_scene_stays(scene, tmp_path):
    assert _make() == {"FINISHED"}
    before = _snapshot()
    scene.relief.recipe = str(tmp_path / "missing.yaml")
    with pytest.raises(RuntimeError) as err:
        _make()
    assert "recipe not found" in str(err.value) and "Traceback" not in str(err.value)
    assert _snapshot() == before
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nnodes:\n  model: {type: render_mesh, params: {size: -3}}\n")
    scene.relief.recipe = str(bad)
    with pytest.raises(RuntimeError) as err:
        _make()
    message = str(err.value).strip()
    assert "error:" in message and "bad.yaml" in message, message
    assert len(message.splitlines()) == 1 and "Traceback" not in message
    assert _snapshot() == before
    level, line = sys.modules[f"{PKG}.operators"].last_result()
    assert level == "ERROR" and line.startswith("error:")


def test_cancel_ends_the_run_and_its_processes(scene, addon, tmp_path, monkeypatch):
    monkeypatch.setenv("RELIEF_CACHE_DIR", str(tmp_path / "cold"))  # nothing cached: it runs
    scene.relief.size = 1024
    before, left = _snapshot(), _leftovers()
    assert bpy.ops.relief.make(view_quaternion=_front()) == {"FINISHED"}  # returns at once
    state = addon["operators"].State
    job = state.job
    assert job is not None and job.run.proc.poll() is None
    pid = job.pid
    time.sleep(1.0)
    assert bpy.ops.relief.cancel() == {"FINISHED"}
    assert state.job is None
    deadline = time.time() + 10
    while time.time() < deadline:
        try:
            os.killpg(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    with pytest.raises(ProcessLookupError):
        os.killpg(pid, 0)
    assert _snapshot() == before and _leftovers() <= left
    assert addon["operators"].last_result()[1] == "cancelled"


def test_relief_is_found_in_the_venv_above_a_recipe_of_ones_own(scene, monkeypatch):
    prefs = bpy.context.preferences.addons[PKG].preferences
    prefs.relief_path = ""
    path = os.pathsep.join(p for p in os.environ.get("PATH", "").split(os.pathsep)
                           if not os.path.exists(os.path.join(p, "relief")))
    monkeypatch.setenv("PATH", path)
    scene.relief.recipe = str(ROOT / "graphs" / "from_model.yaml")
    try:
        assert _make() == {"FINISHED"}
    finally:
        prefs.relief_path = str(RELIEF)
    obj = bpy.data.objects["Suzanne_relief"]
    assert obj["relief_recipe"] == str(ROOT / "graphs" / "from_model.yaml")
    assert _manifold(obj.data) and _report(obj)["recipe"].endswith("from_model.yaml")


def _api(url: str, path: str, body: dict) -> dict:
    base, token = url.split("/?token=")
    req = urllib.request.Request(base + path, data=json.dumps(body).encode(), method="POST",
                                 headers={"X-Relief-Token": token,
                                          "Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=60) as resp:
        return json.loads(resp.read())


def test_the_studio_opens_and_make_relief_takes_what_it_saved(scene, addon, monkeypatch):
    import webbrowser

    opened = []
    monkeypatch.setattr(webbrowser, "open", lambda url, *a, **k: opened.append(url) or True)
    scene.relief.lambda_ = 0.2
    assert bpy.ops.relief.studio(wait=True, view_quaternion=_front()) == {"FINISHED"}
    session = addon["operators"].State.studio
    url = session.studio.url
    deadline = time.time() + 10
    while not opened and time.time() < deadline:
        time.sleep(0.05)
    assert opened == [url] and url.startswith("http://127.0.0.1:")
    text = pathlib.Path(session.recipe_path).read_text()
    assert "lambda: 0.2" in text and "size: 128" in text
    _api(url, "/api/set", {"node": "relief", "param": "lambda", "value": 0.65})
    _api(url, "/api/set", {"node": "boost", "param": "gamma", "value": 1.25})
    saved = _api(url, "/api/save", {})
    assert saved["saved"].endswith("recipe.yaml")
    assert _make() == {"FINISHED"}
    assert math.isclose(scene.relief.lambda_, 0.65, rel_tol=1e-6)
    assert math.isclose(scene.relief.gamma, 1.25, rel_tol=1e-6)
    obj = bpy.data.objects["Suzanne_relief"]
    assert obj["relief_params"]["relief.lambda"] == 0.65
    assert obj["relief_params"]["boost.gamma"] == 1.25
    folder, proc = session.folder, session.studio.proc
    assert bpy.ops.relief.stop_studio() == {"FINISHED"}
    assert proc.poll() is not None and not os.path.exists(folder)
