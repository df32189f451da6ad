"""The studio's second round through Starlette's test client: /api/mesh (the 3D view's GLB,
checked with trimesh against the export's solid), /api/values, gestures and the history,
presets, start-up values on Save, exported files, module scripts, painted masks that follow
their input's size, and failed and blocked nodes."""

from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest
import trimesh
from PIL import Image

from tests.studio.conftest import client_of, close_studio, open_studio


def _glb(resp) -> trimesh.Trimesh:
    assert resp.status_code == 200, resp.text
    assert resp.headers["content-type"] == "model/gltf-binary"
    assert resp.content[:4] == b"glTF"
    return trimesh.load(io.BytesIO(resp.content), file_type="glb", force="mesh", process=False)


def _one_line_error(resp, status):
    assert resp.status_code == status, resp.text
    body = resp.json()
    assert isinstance(body["error"], str) and "\n" not in body["error"]
    return body


def _in_metres(stl: trimesh.Trimesh) -> np.ndarray:
    """An STL's vertices (mm, +z up) as the GLB writer puts them (metres, +y up)."""
    v = np.asarray(stl.vertices, np.float64)
    return np.stack([v[:, 0], v[:, 2], -v[:, 1]], 1) / 1000.0


def _same_solid(glb: trimesh.Trimesh, stl: trimesh.Trimesh):
    assert len(glb.faces) == len(stl.faces)
    a = np.asarray(glb.vertices)[np.asarray(glb.faces)].reshape(-1, 9)
    b = _in_metres(stl)[np.asarray(stl.faces)].reshape(-1, 9)
    order = lambda x: x[np.lexsort(np.round(x, 7).T[::-1])]  # noqa: E731
    assert np.allclose(order(a), order(b), atol=1e-7)


def test_mesh_of_a_mesh_node_is_the_exports_solid_in_metres(client, studio, tmp_path):
    r = client.get("/api/mesh?node=solid&after=0&exact=1")
    glb = _glb(r)
    assert "x-relief-display" not in r.headers
    assert int(r.headers["x-relief-triangles"]) == len(glb.faces)
    assert r.headers["x-relief-watertight"] == "yes" and glb.is_watertight
    assert int(r.headers["x-relief-stl-bytes"]) == 84 + 50 * len(glb.faces)
    assert client.post("/api/export").status_code == 200
    stl = trimesh.load(tmp_path / "out" / "small.stl", process=False)
    assert int(r.headers["x-relief-stl-bytes"]) == (tmp_path / "out" / "small.stl").stat().st_size
    _same_solid(glb, stl)
    assert np.allclose(glb.bounds, [[0, 0, -0.03], [0.04, 0.004, 0]], atol=1e-6)  # 40 x 30 x 4 mm
    # without exact=1 a picture this small gets the exact solid too (no display copy)
    r2 = client.get("/api/mesh?node=solid&after=0")
    assert r2.content == r.content and "x-relief-display" not in r2.headers


def test_mesh_display_copy_is_labelled_and_the_exact_solid_follows(client, studio, monkeypatch):
    from studio import previews

    monkeypatch.setattr(previews, "DISPLAY_SAMPLES", 32)  # the 96 px scene: every 3rd sample
    client.post("/api/set", json={"node": "relief", "param": "lambda", "value": 0.2})
    r = client.get("/api/mesh?node=solid&after=1")
    glb = _glb(r)
    assert r.headers["x-relief-display"] == "simplified to 1.2 mm"  # 40 mm / 96 px * 3
    assert int(r.headers["x-relief-triangles"]) == len(glb.faces) and glb.is_watertight
    assert r.headers["x-relief-watertight"] == "yes" and int(r.headers["x-relief-change"]) >= 1
    exact = client.get("/api/mesh?node=solid&after=1&exact=1")
    solid = _glb(exact)
    assert "x-relief-display" not in exact.headers
    assert len(solid.faces) > 4 * len(glb.faces)
    assert np.allclose(glb.bounds[:, [0, 2]], solid.bounds[:, [0, 2]], atol=1e-6)  # same plate
    # once the exact solid is made it is what the view gets, until a change reaches it
    again = client.get("/api/mesh?node=solid&after=1")
    assert again.content == exact.content and "x-relief-display" not in again.headers
    client.post("/api/set", json={"node": "relief", "param": "lambda", "value": 0.3})
    assert "x-relief-display" in client.get("/api/mesh?node=solid&after=2").headers


def test_mesh_of_a_height_is_its_relief_with_the_mesh_nodes_defaults(client, studio):
    from nodes.mesh.node import relief_mesh

    r = client.get("/api/mesh?node=relief&after=0")
    glb = _glb(r)
    assert int(r.headers["x-relief-triangles"]) == len(glb.faces)
    assert r.headers["x-relief-watertight"] == "yes" and glb.is_watertight
    height = studio.session.result("relief").values["height"]
    want = relief_mesh(height, None)  # width 100 mm, depth 5, base 2: the declared defaults
    stl = trimesh.Trimesh(want.vertices, want.faces, process=False)
    _same_solid(glb, stl)
    assert r.headers["x-relief-extent-mm"] == "100 75 7"


def test_mesh_requests_that_are_refused(client, studio):
    from starlette.testclient import TestClient

    _one_line_error(client.get("/api/mesh?node=solid&after=x"), 400)
    _one_line_error(client.get("/api/mesh?node=solid&after=-1"), 400)
    _one_line_error(client.get("/api/mesh?node=solid&after=7"), 409)
    body = _one_line_error(client.get("/api/mesh?node=look&after=0"), 400)
    assert "no mesh or height output" in body["error"] and "image" in body["error"]
    _one_line_error(client.get("/api/mesh?node=solid&after=0&port=nope"), 400)
    _one_line_error(client.get("/api/mesh?node=nope&after=0"), 404)
    _one_line_error(client.get("/api/mesh"), 400)
    with TestClient(studio.app, base_url="http://testserver") as c:
        _one_line_error(c.get("/api/mesh?node=solid&after=0"), 401)
        _one_line_error(c.get("/api/mesh?node=solid&after=0&token=foreign"), 403)
        _one_line_error(c.get("/api/mesh?node=solid&after=0",
                              headers={"X-Relief-Token": studio.token,
                                       "Origin": "http://evil.example"}), 403)


def test_module_scripts_carry_the_token_in_their_path(studio):
    from starlette.testclient import TestClient

    t = studio.token
    with TestClient(studio.app, base_url="http://testserver") as c:
        r = c.get(f"/m/{t}/view3d.js")
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/javascript")
        assert "./three/three.module.min.js" in r.text
        three = c.get(f"/m/{t}/three/three.module.min.js")
        assert three.status_code == 200 and "./three.core.min.js" in three.text
        assert c.get(f"/m/{t}/three/three.core.min.js").status_code == 200
        assert "./three.module.min.js" in c.get(f"/m/{t}/three/OrbitControls.js").text
        _one_line_error(c.get("/m/wrong/view3d.js"), 403)
        _one_line_error(c.get(f"/m/x{t}/three/three.core.min.js"), 403)
        for bad in ("three/LICENSE", "three/README.md", "style.css", "nope.js",
                    "three/sub/x.js", "three/..%2f..%2fserver.py", "%2e%2e/server.py"):
            _one_line_error(c.get(f"/m/{t}/{bad}"), 404)
        for bad in ("../server.py", "three/../../server.py"):  # the URL is normalised first
            assert c.get(f"/m/{t}/{bad}").status_code in (403, 404)
        page = c.get(f"/?token={t}")
        csp = page.headers["content-security-policy"]
        assert "script-src 'self'" in csp and "unsafe" not in csp
        assert f'src="/m/{t}/view3d.js"' in page.text


def test_values_give_heights_and_their_mm(client, studio):
    from nodes.mesh.solid import checked_heights

    r = client.get("/api/values?node=relief&after=0")
    assert r.status_code == 200, r.text
    w, h = map(int, r.headers["x-relief-size"].split())
    height = studio.session.result("relief").values["height"]
    data = np.frombuffer(r.content, "<f4")
    assert data.size == 2 * w * h and (h, w) == height.shape
    assert np.array_equal(data[:w * h].reshape(h, w), height.astype(np.float32), equal_nan=True)
    info = json.loads(r.headers["x-relief-mm"])
    assert info == {"node": "solid", "px_mm": pytest.approx(40 / 96)}
    zmm, used, _ = checked_heights(height, None, 40, 3, 1, "plate")
    assert np.allclose(data[w * h:].reshape(h, w)[used], zmm[used], atol=1e-5)
    r = client.get("/api/values?node=scene&after=0&port=normals")
    assert r.status_code == 200 and "x-relief-mm" not in r.headers
    assert np.frombuffer(r.content, "<f4").size == 3 * w * h
    _one_line_error(client.get("/api/values?node=look&after=0"), 400)


def test_a_gesture_is_one_undo_step_and_the_history_goes_to_any_step(client, studio):
    for v in (0.1, 0.2, 0.3, 0.4):
        client.post("/api/set", json={"node": "relief", "param": "lambda", "value": v,
                                      "gesture": "drag-1"})
    client.post("/api/set", json={"node": "boost", "param": "beta", "value": 2.0})
    client.post("/api/set", json={"node": "relief", "param": "lambda", "value": 0.6,
                                  "gesture": "drag-2"})
    s = client.get("/api/status").json()
    assert s["undo"] == 3
    assert s["history"] == {"done": ["relief.lambda = 0.4", "boost.beta = 2.0",
                                     "relief.lambda = 0.6"], "undone": []}
    client.post("/api/undo")
    assert studio.session.value("relief", "lambda") == 0.4
    r = client.post("/api/history", json={"steps": 0})
    assert r.status_code == 200, r.text
    assert studio.session.value("relief", "lambda") == 0.05
    assert studio.session.value("boost", "beta") == 1.2
    client.post("/api/history", json={"steps": 2})
    assert studio.session.value("relief", "lambda") == 0.4
    assert studio.session.value("boost", "beta") == 2.0
    assert client.get("/api/status").json()["history"]["undone"] == ["relief.lambda = 0.6"]
    _one_line_error(client.post("/api/history", json={"steps": 9}), 409)
    _one_line_error(client.post("/api/history", json={"steps": "x"}), 400)
    _one_line_error(client.post("/api/set", json={"node": "relief", "param": "lambda",
                                                  "value": 0.1, "gesture": ["x"]}), 400)


def test_a_preset_is_applied_live_as_one_undo_step(client, studio):
    names = {p["name"]: p for p in client.get("/api/presets").json()["presets"]}
    assert "tune_detail" in names["hybrid"]["applies"]
    r = client.post("/api/preset", json={"name": "hybrid"})
    assert r.status_code == 200, r.text
    s = studio.session
    assert s.value("relief", "lambda") == 0.1 and s.value("boost", "beta") == 1.3
    assert s.value("body", "sigma") == 16.0
    st = client.get("/api/status").json()
    assert st["undo"] == 1 and st["history"]["done"] == ["preset hybrid"]
    client.post("/api/undo")
    assert s.value("relief", "lambda") == 0.05 and s.value("boost", "beta") == 1.2
    assert s.value("body", "sigma") == 4.0
    _one_line_error(client.post("/api/preset", json={"name": "nope"}), 400)
    _one_line_error(client.post("/api/preset", json={"name": "../x"}), 400)
    _one_line_error(client.post("/api/preset", json={"name": "sun"}), 400)  # no such node type


def test_startup_values_are_written_only_if_confirmed(recipe, tmp_path):
    from graph.cache import DiskStore, MemoryStore
    from graph.live import Session
    from graph.params import PRESET_DIR
    from graph.registry import default_registry
    from studio.server import Studio

    original = recipe.read_bytes()
    store = MemoryStore(DiskStore(tmp_path / "cache"), write_behind=True)
    session = Session(recipe, default_registry(), store, preset_search=[PRESET_DIR],
                      sets=["scene.size=64"])
    st = Studio(session, out_dir=tmp_path / "out", hosts={"testserver"})
    try:
        with client_of(st) as c:
            assert c.get("/api/status").json()["startup"] == ["scene.size=64"]
            body = _one_line_error(c.post("/api/save", json={}), 409)
            assert body["startup"] == ["scene.size=64"]
            assert recipe.read_bytes() == original
            r = c.post("/api/save", json={"startup": False})
            assert r.status_code == 200 and r.json()["kept_out"] == ["scene.size=64"]
            assert recipe.read_bytes() == original  # nothing else changed
            assert session.value("scene", "size") == 64  # still the session's value
            c.post("/api/set", json={"node": "relief", "param": "lambda", "value": 0.3})
            c.post("/api/save", json={"startup": False})
            text = recipe.read_text()
            assert "lambda: 0.3" in text and "size: 96" in text
            r = c.post("/api/save", json={"startup": True})
            assert r.status_code == 200 and r.json()["startup"] == ["scene.size=64"]
            assert "size: 64" in recipe.read_text()
            assert c.get("/api/status").json()["startup"] == []
    finally:
        close_studio(st)


def test_export_lists_its_files_and_serves_only_those(client, studio, recipe, tmp_path):
    from starlette.testclient import TestClient

    _one_line_error(client.get("/api/file?name=small.stl"), 404)  # nothing exported yet
    r = client.post("/api/export")
    files = {f["name"]: f for f in r.json()["files"]}
    assert set(files) == {"small.stl", "preview.png", "height.npy"}
    got = client.get(files["small.stl"]["url"])
    assert got.status_code == 200
    assert got.content == (tmp_path / "out" / "small.stl").read_bytes()
    assert files["small.stl"]["bytes"] == len(got.content)
    assert "attachment" in got.headers["content-disposition"]
    (tmp_path / "out" / "other.txt").write_text("not exported")
    for bad in ("other.txt", "../work/small.yaml", str(recipe), "", "report.json"):
        _one_line_error(client.get(f"/api/file?name={bad}"), 404)
    with TestClient(studio.app, base_url="http://testserver") as c:
        _one_line_error(c.get("/api/file?name=small.stl&token=foreign"), 403)


def _png_b64(mask: np.ndarray) -> str:
    rgba = np.zeros(mask.shape + (4,), np.uint8)
    rgba[mask] = 255
    buf = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def test_a_painted_mask_follows_its_inputs_new_size(client, studio, recipe):
    mask = np.zeros((72, 96), bool)
    mask[20:50, 30:70] = True
    r = client.post("/api/mask", json={"name": "body.png", "png": _png_b64(mask),
                                       "node": "body", "port": "mask"})
    assert r.status_code == 200, r.text
    n = client.post("/api/set", json={"node": "scene", "param": "size",
                                      "value": 64}).json()["change"]
    r = client.get(f"/api/preview?node=body&after={n}")
    assert r.status_code == 200, r.text
    got = np.asarray(Image.open(recipe.parent / "body.png"))
    assert got.shape == (48, 64) and got[25, 33] == 255 and got[2, 2] == 0
    warnings = client.get("/api/status").json()["warnings"]
    assert any("body.png was 96x72: rescaled to 64x48" in w for w in warnings)


def test_a_failed_input_blocks_the_nodes_below_it(tmp_path):
    from tests.studio.conftest import RECIPE

    folder = tmp_path / "work"
    folder.mkdir()
    Image.fromarray(np.full((72, 96), 255, np.uint8)).save(folder / "cut.png")
    text = RECIPE.replace("    in: {height: relief}\n    params: {width_mm: 40",
                          "    in: {height: relief, mask: cut}\n    params: {width_mm: 40")
    text = text.replace("  solid:\n", "  cut:\n    type: load_mask\n    params: {path: cut.png}\n"
                        "  solid:\n")
    (folder / "small.yaml").write_text(text)
    st = open_studio(folder / "small.yaml", tmp_path)
    try:
        with client_of(st) as c:
            assert c.get("/api/preview?node=look&after=0").status_code == 200
            (folder / "cut.png").unlink()  # gone after the plan was made
            body = _one_line_error(c.get("/api/mesh?node=solid&after=0&exact=1"), 422)
            assert body["node"] == "cut" and "cut.png" in body["error"]
            s = c.get("/api/status").json()
            assert s["nodes"]["cut"]["state"] == "failed"
            assert s["blocked"] == {"solid": "cut"}
            assert s["nodes"]["solid"]["state"] != "queued"
    finally:
        close_studio(st)
