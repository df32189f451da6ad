"""Every endpoint of the studio through Starlette's test client: the checks that refuse
(token, Host, Origin, bodies), the API's answers, save and export."""

from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest
from PIL import Image

from tests.helpers import run_cli

ENDPOINTS = [("GET", "/"), ("GET", "/static/app.js"), ("GET", "/api/graph"),
             ("POST", "/api/set"), ("GET", "/api/preview?node=look"), ("GET", "/api/status"),
             ("GET", "/api/events"), ("POST", "/api/save"), ("POST", "/api/export"),
             ("POST", "/api/undo"), ("POST", "/api/redo"), ("POST", "/api/mask"),
             ("GET", "/api/mesh?node=solid"), ("GET", "/api/values?node=relief"),
             ("POST", "/api/history"), ("GET", "/api/presets"), ("POST", "/api/preset"),
             ("GET", "/api/file?name=small.stl"), ("GET", "/static/measure.js")]


def _png(resp) -> np.ndarray:
    """The preview as the page shows it: RGB (a grey one is sent as one channel)."""
    assert resp.status_code == 200, resp.text
    assert resp.headers["content-type"] == "image/png"
    return np.asarray(Image.open(io.BytesIO(resp.content)).convert("RGB"))


def _one_line_error(resp, status):
    assert resp.status_code == status, resp.text
    body = resp.json()
    assert isinstance(body["error"], str) and "\n" not in body["error"]
    assert "Traceback" not in body["error"]
    return body


@pytest.mark.parametrize("method,url", ENDPOINTS)
def test_token_missing_or_wrong_is_refused(studio, method, url):
    from starlette.testclient import TestClient

    with TestClient(studio.app, base_url="http://testserver") as c:
        _one_line_error(c.request(method, url), 401)
        _one_line_error(c.request(method, url, headers={"X-Relief-Token": "x" + studio.token}),
                        403)
        sep = "&" if "?" in url else "?"
        _one_line_error(c.request(method, f"{url}{sep}token=wrong"), 403)
    assert studio.session.change == 0  # nothing was done


def test_token_in_query_or_header_is_accepted(studio, client):
    from starlette.testclient import TestClient

    with TestClient(studio.app, base_url="http://testserver") as c:
        assert c.get(f"/api/status?token={studio.token}").status_code == 200
        page = c.get(f"/?token={studio.token}")
        assert page.status_code == 200 and studio.token in page.text
        assert "<script" in page.text and "http" not in page.text.split("<body")[0].replace(
            'http-equiv', '')  # no CDN: nothing is fetched from elsewhere
    assert client.get("/api/status").status_code == 200


@pytest.mark.parametrize("method,url", ENDPOINTS)
def test_foreign_host_and_origin_are_refused(client, method, url):
    body = _one_line_error(client.request(method, url, headers={"Host": "evil.example"}), 403)
    assert "Host" in body["error"]
    body = _one_line_error(client.request(method, url,
                                          headers={"Origin": "http://evil.example"}), 403)
    assert "origin" in body["error"]
    _one_line_error(client.request(method, url, headers={"Origin": "null"}), 403)


def test_own_origin_is_accepted(client):
    assert client.get("/api/status", headers={"Origin": "http://testserver"}).status_code == 200


def test_listening_on_every_address_accepts_ip_literals_only(studio):
    from starlette.testclient import TestClient

    studio.any_ip, studio.port = True, 8765
    with TestClient(studio.app, headers={"X-Relief-Token": studio.token}) as c:
        for host, status in [("192.0.2.7:8765", 200), ("[2001:db8::1]:8765", 200),
                             ("192.0.2.7:9999", 403), ("rebind.example:8765", 403)]:
            assert c.get("/api/status", headers={"Host": host}).status_code == status, host
        assert c.get("/api/status", headers={"Host": "192.0.2.7:8765",
                                             "Origin": "http://192.0.2.8:8765"}).status_code == 403


def test_oversized_body_is_refused(client):
    _one_line_error(client.post("/api/set", content=b"x",
                                headers={"Content-Length": str(1 << 30)}), 413)


def test_graph_lists_nodes_ports_params_and_declarations(client):
    g = client.get("/api/graph").json()
    nodes = {n["id"]: n for n in g["nodes"]}
    assert list(nodes) == ["scene", "split", "body", "boost", "merged", "grad", "relief", "solid",
                           "look"]
    lam = next(p for p in nodes["relief"]["params"] if p["name"] == "lambda")
    assert lam["value"] == 0.05 and lam["source"] == "recipe" and lam["kind"] == "float"
    assert lam["ge"] == 0 and lam["doc"]
    boundary = next(p for p in nodes["relief"]["params"] if p["name"] == "boundary")
    assert "zero" in boundary["choices"]
    assert {"from": "grad", "port": "gradient", "to": "relief", "input": "gradient"} in g["edges"]
    assert nodes["relief"]["inputs"][0]["source"] == {"node": "grad", "port": "gradient"}
    assert g["layout"]["scene"][0] == 0 and g["layout"]["look"][0] > g["layout"]["relief"][0]
    assert {o["name"] for o in g["outputs"]} == {"small.stl", "preview.png", "height.npy"}


def test_set_numbers_changes_and_preview_waits_for_them(client, studio):
    before = _png(client.get("/api/preview?node=look&after=0"))
    r = client.post("/api/set", json={"node": "relief", "param": "lambda", "value": 2.0})
    assert r.status_code == 200 and r.json() == {"change": 1}
    resp = client.get("/api/preview?node=look&after=1")
    assert int(resp.headers["x-relief-change"]) >= 1
    after = _png(resp)
    assert after.shape == before.shape and np.abs(after.astype(int) - before).max() > 10
    assert client.post("/api/set", json={"node": "relief", "param": "lambda",
                                          "value": 0.05}).json() == {"change": 2}
    again = _png(client.get("/api/preview?node=look&after=2"))
    assert np.array_equal(again, before)  # the same params give the same picture
    states = client.get("/api/status").json()["nodes"]
    assert states["solid"]["state"] == "idle"  # the mesh is built only on export


def test_bad_values_get_the_command_lines_messages(client, recipe, tmp_path, capsys):
    cases = [("relief", "lambda", -1, "relief.lambda=-1"),
             ("relief", "boundary", "zeroo", "relief.boundary=zeroo"),
             ("relief", "lamda", 1.0, "relief.lamda=1.0"),
             ("split", "sigma_c", "big", "split.sigma_c=big")]
    for node, param, value, cli_set in cases:
        body = _one_line_error(client.post("/api/set", json={"node": node, "param": param,
                                                             "value": value}), 400)
        code, _, err = run_cli(["run", recipe, "--set", cli_set, "--out", tmp_path / "o",
                                "--cache-dir", tmp_path / "c"], capsys)
        assert code == 2
        assert err.strip() == f"error: {body['error']}"
        assert body["node"] == node
    body = _one_line_error(client.post("/api/set", json={"node": "relif", "param": "lambda",
                                                         "value": 1}), 400)
    assert "did you mean 'relief'" in body["error"]
    assert client.get("/api/status").json()["change"] == 0


def test_malformed_requests_get_one_line_errors_and_the_server_keeps_serving(client):
    _one_line_error(client.post("/api/set", content=b"{not json"), 400)
    _one_line_error(client.post("/api/set", json=[1, 2]), 400)
    _one_line_error(client.post("/api/set", json={"node": "relief"}), 400)
    _one_line_error(client.get("/api/preview"), 400)
    _one_line_error(client.get("/api/preview?node=look&after=x"), 400)
    _one_line_error(client.get("/api/preview?node=look&after=5"), 409)
    _one_line_error(client.get("/api/preview?node=nope"), 404)
    _one_line_error(client.get("/api/preview?node=scene&port=nope"), 400)
    _one_line_error(client.get("/api/nothing"), 404)
    _one_line_error(client.get("/api/set"), 405)
    _one_line_error(client.get("/static/../server.py"), 404)
    _one_line_error(client.post("/api/undo"), 409)
    assert client.get("/api/status").status_code == 200


def test_previews_by_type(client):
    normals = _png(client.get("/api/preview?node=scene&port=normals"))
    mask = _png(client.get("/api/preview?node=scene&port=mask"))
    grad = _png(client.get("/api/preview?node=grad"))
    height = _png(client.get("/api/preview?node=relief"))
    lit = _png(client.get("/api/preview?node=relief&azimuth=135&elevation=30"))
    for pic in (normals, mask, grad, height):
        assert pic.shape == (normals.shape[0], 96, 3)
    fg = mask[:, :, 0] == 255
    assert set(np.unique(mask)) <= {0, 40, 255} and fg.any() and (~fg).any()
    # normals: blue (z toward the viewer) dominates on the foreground
    assert normals[fg][:, 2].mean() > 180
    assert grad[fg].mean() > grad[~fg].mean()
    assert np.abs(lit.astype(int) - height).max() > 20  # the light moves
    small = _png(client.get("/api/preview?node=relief&size=48"))
    assert max(small.shape[:2]) <= 48


def test_mesh_preview_is_a_shaded_view(client):
    pic = _png(client.get("/api/preview?node=solid"))
    assert pic.ndim == 3 and (pic != 40).any() and (pic == 40).any()


def test_status_and_events(client):
    s = client.get("/api/status").json()
    assert s["change"] == 0 and set(s["nodes"]) >= {"scene", "look"}
    assert s["nodes"]["look"]["state"] == "idle"


def test_save_keeps_everything_but_the_changed_values(client, recipe):
    original = recipe.read_text()
    for node, param, value in [("relief", "lambda", 0.25), ("boost", "beta", 2.0),
                               ("body", "region", {"frac": [0.1, 0.2, 0.5, 0.4]})]:
        assert client.post("/api/set", json={"node": node, "param": param,
                                              "value": value}).status_code == 200
    r = client.post("/api/save")
    assert r.status_code == 200, r.text
    saved = recipe.read_text()
    expected = (original.replace("lambda: 0.05,", "lambda: 0.25,")
                .replace("beta: 1.2     # boost", "beta: 2.0     # boost")
                .replace("params: {op: smooth, sigma: 4.0, strength: 1.0}",
                         "params: {op: smooth, sigma: 4.0, strength: 1.0, "
                         "region: {frac: [0.1, 0.2, 0.5, 0.4]}}"))
    assert expected != original and saved == expected
    g = client.get("/api/graph").json()
    relief = next(n for n in g["nodes"] if n["id"] == "relief")
    lam = next(p for p in relief["params"] if p["name"] == "lambda")
    assert lam["value"] == 0.25 and lam["source"] == "recipe"


def test_save_as_writes_a_new_file_in_the_recipes_folder_only(client, recipe):
    original = recipe.read_text()
    client.post("/api/set", json={"node": "relief", "param": "lambda", "value": 0.5})
    r = client.post("/api/save", json={"path": "tuned.yaml"})
    assert r.status_code == 200, r.text
    assert recipe.read_text() == original
    assert (recipe.parent / "tuned.yaml").read_text() == original.replace("lambda: 0.05",
                                                                          "lambda: 0.5")
    for bad in ("../escape.yaml", "/tmp/x.yaml", "sub/x.yaml", "x.txt", ".hidden.yaml"):
        _one_line_error(client.post("/api/save", json={"path": bad}), 400)
    assert not (recipe.parent.parent / "escape.yaml").exists()


def test_export_gives_the_bytes_relief_run_gives(client, studio, recipe, tmp_path, capsys):
    client.post("/api/set", json={"node": "relief", "param": "lambda", "value": 0.2})
    client.post("/api/set", json={"node": "boost", "param": "gamma", "value": 0.8})
    r = client.post("/api/export")
    assert r.status_code == 200, r.text
    assert set(r.json()["outputs"]) == {"small.stl", "preview.png", "height.npy"}
    code, _, err = run_cli(["run", recipe, "--set", "relief.lambda=0.2", "--set",
                            "boost.gamma=0.8", "--out", tmp_path / "cli", "--cache-dir",
                            tmp_path / "fresh", "-q"], capsys)
    assert code == 0, err
    for name in ("small.stl", "preview.png", "height.npy"):
        assert (tmp_path / "out" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    # results are shared both ways: relief run finds what the studio computed
    code, _, err = run_cli(["run", recipe, "--set", "relief.lambda=0.2", "--set",
                            "boost.gamma=0.8", "--out", tmp_path / "cli2", "--cache-dir",
                            tmp_path / "cache", "--report", tmp_path / "rep.json", "-q"], capsys)
    rep = json.loads((tmp_path / "rep.json").read_text())
    assert {n["status"] for n in rep["nodes"].values()} == {"cached"}


def test_painted_mask_is_written_beside_the_recipe(client, recipe):
    img = np.zeros((20, 30, 4), np.uint8)
    img[5:10, 5:20] = 255
    buf = io.BytesIO()
    Image.fromarray(img, "RGBA").save(buf, format="PNG")
    data = base64.b64encode(buf.getvalue()).decode()
    r = client.post("/api/mask", json={"name": "paint.png", "png": data})
    assert r.status_code == 200, r.text
    got = np.asarray(Image.open(recipe.parent / "paint.png"))
    assert got.shape == (20, 30) and got[7, 10] == 255 and got[0, 0] == 0
    assert (got == 255).sum() == 5 * 15
    for bad in ({"name": "../x.png", "png": data}, {"name": "x.jpg", "png": data},
                {"name": "x.png", "png": "!!"}, {"name": "x.png",
                                                 "png": base64.b64encode(b"GIF89a").decode()}):
        _one_line_error(client.post("/api/mask", json=bad), 400)


def test_undo_redo_over_the_api(client):
    client.post("/api/set", json={"node": "relief", "param": "lambda", "value": 0.3})
    assert client.post("/api/undo").json() == {"change": 2}
    g = client.get("/api/graph").json()
    lam = next(p for n in g["nodes"] if n["id"] == "relief" for p in n["params"]
               if p["name"] == "lambda")
    assert lam["value"] == 0.05
    assert client.post("/api/redo").json() == {"change": 3}


# -- painted masks wired into the recipe --------------------------------------------------------
def _painted(w, h, box) -> str:
    """A painted picture as the page sends it: RGBA, white opaque where painted, transparent
    elsewhere; ``box`` = (x0, y0, x1, y1) painted."""
    img = np.zeros((h, w, 4), np.uint8)
    x0, y0, x1, y1 = box
    img[y0:y1, x0:x1] = 255
    buf = io.BytesIO()
    Image.fromarray(img, "RGBA").save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def _graph(client):
    g = client.get("/api/graph").json()
    return {n["id"]: n for n in g["nodes"]}, g


def _source(nodes, nid, port):
    return next(i["source"] for i in nodes[nid]["inputs"] if i["name"] == port)


def _variant(tmp_path, old, new):
    from tests.studio.conftest import RECIPE

    assert old in RECIPE
    folder = tmp_path / "work"
    folder.mkdir()
    path = folder / "small.yaml"
    path.write_text(RECIPE.replace(old, new))
    return path


def test_painted_mask_for_a_port_fed_by_another_node_adds_a_load_mask(client, studio, recipe):
    original = recipe.read_text()
    base = studio.session.result("split").values["base"]
    h, w = base.shape[:2]
    before = studio.session.result("body").values["normals"]
    scene = studio.session.result("scene").values["mask"]
    r = client.post("/api/mask", json={"name": "body_mask.png", "node": "body", "port": "mask",
                                       "png": _painted(w, h, (0, 0, w // 3, h))})
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["node"] == "body_mask" and got["added"] is True and got["change"] == 1
    assert got["wired"] == "body.mask" and got["replaced"] == "scene.mask"
    nodes, g = _graph(client)
    assert list(nodes)[list(nodes).index("body") - 1] == "body_mask"  # placed before its reader
    assert nodes["body_mask"]["type"] == "load_mask"
    path = next(p for p in nodes["body_mask"]["params"] if p["name"] == "path")
    assert path["value"] == "body_mask.png"
    assert _source(nodes, "body", "mask") == {"node": "body_mask", "port": "mask"}
    assert _source(nodes, "relief", "mask") == {"node": "scene", "port": "mask"}  # untouched
    assert {"from": "body_mask", "port": "mask", "to": "body", "input": "mask"} in g["edges"]
    # the preview recomputes with the painted mask: the right part of the object is no longer
    # smoothed (the split's base there), the left part is as before
    after = studio.session.result("body", 1).values["normals"]
    right = np.zeros((h, w), bool)
    right[:, w // 3 + 20:] = True  # past the blend at the border (sigma 4 px)
    right &= scene
    assert right.sum() > 200
    assert np.abs(before[right] - base[right]).max() > 0.05
    assert np.allclose(after[right], base[right], atol=1e-4)
    assert np.array_equal(studio.session.result("body_mask").values["mask"][:, : w // 3],
                          np.ones((h, w // 3), bool))
    # undo takes the wiring back, redo brings it again
    assert client.post("/api/undo").json() == {"change": 2}
    nodes, _ = _graph(client)
    assert "body_mask" not in nodes
    assert _source(nodes, "body", "mask") == {"node": "scene", "port": "mask"}
    assert np.array_equal(studio.session.result("body", 2).values["normals"], before)
    assert client.post("/api/redo").json() == {"change": 3}
    nodes, _ = _graph(client)
    assert _source(nodes, "body", "mask") == {"node": "body_mask", "port": "mask"}
    # save writes the node and the wire, every other byte kept
    assert client.post("/api/save").status_code == 200
    expected = original.replace(
        "  body:\n    type: edit_region\n    in: {normals: split.base, mask: scene.mask}\n",
        "  body_mask:\n    type: load_mask\n    params: {path: body_mask.png}\n"
        "  body:\n    type: edit_region\n    in: {normals: split.base, mask: body_mask}\n")
    assert expected != original and recipe.read_text() == expected
    nodes, _ = _graph(client)
    path = next(p for p in nodes["body_mask"]["params"] if p["name"] == "path")
    assert path["source"] == "recipe"  # read back from the file


def test_saved_wiring_is_found_by_a_new_studio_and_by_relief_run(client, studio, recipe,
                                                                 tmp_path, capsys):
    from tests.studio.conftest import close_studio, open_studio

    w, h = 96, studio.session.result("scene").values["mask"].shape[0]
    client.post("/api/mask", json={"name": "left.png", "node": "body", "port": "mask",
                                   "png": _painted(w, h, (0, 0, 40, h))})
    assert client.post("/api/save").status_code == 200
    painted = studio.session.result("body", studio.session.change).values["normals"]
    again = open_studio(recipe, tmp_path / "second")
    try:
        entry = again.session.recipe.nodes["body_mask"]
        assert entry.type == "load_mask" and entry.params == {"path": "left.png"}
        assert again.session.recipe.nodes["body"].inputs["mask"] == "body_mask"
        assert np.array_equal(again.session.result("body").values["normals"], painted)
    finally:
        close_studio(again)
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / "o", "--cache-dir",
                            tmp_path / "c", "-q"], capsys)
    assert code == 0, err
    # undo after the save takes the wiring back, and the next save writes that
    assert client.post("/api/undo").status_code == 200
    assert client.post("/api/save").status_code == 200
    from tests.studio.conftest import RECIPE

    assert recipe.read_text() == RECIPE


def test_painted_mask_for_an_unconnected_port_connects_it(tmp_path):
    from tests.studio.conftest import RECIPE, client_of, close_studio, open_studio

    recipe = _variant(tmp_path, "in: {normals: split.base, mask: scene.mask}",
                      "in: {normals: split.base}")
    st = open_studio(recipe, tmp_path)
    try:
        with client_of(st) as c:
            nodes, _ = _graph(c)
            assert _source(nodes, "body", "mask") is None
            h, w = st.session.result("scene").values["mask"].shape
            r = c.post("/api/mask", json={"name": "region.png", "node": "body", "port": "mask",
                                          "png": _painted(w, h, (10, 10, 50, 36))})
            assert r.status_code == 200, r.text
            assert r.json()["added"] and r.json()["replaced"] is None
            nodes, _ = _graph(c)
            assert _source(nodes, "body", "mask") == {"node": "body_mask", "port": "mask"}
            out = st.session.result("body", r.json()["change"]).values["normals"]
            base = st.session.result("split").values["base"]
            assert np.allclose(out[58:, :], base[58:, :], atol=1e-4)  # edited in the box only
            assert not np.allclose(out[15:31, 15:45], base[15:31, 15:45], atol=1e-3)
            assert c.post("/api/save").status_code == 200
            assert recipe.read_text() == RECIPE.replace(
                "  body:\n    type: edit_region\n    in: {normals: split.base, mask: scene.mask}",
                "  body_mask:\n    type: load_mask\n    params: {path: region.png}\n"
                "  body:\n    type: edit_region\n    in: {normals: split.base, mask: body_mask}")
            assert c.post("/api/undo").json()["change"] > 0
            nodes, _ = _graph(c)
            assert _source(nodes, "body", "mask") is None and "body_mask" not in nodes
    finally:
        close_studio(st)


def test_painted_mask_for_a_port_with_its_own_load_mask_sets_its_path(tmp_path):
    from tests.studio.conftest import client_of, close_studio, open_studio

    recipe = _variant(tmp_path, "  body:\n    type: edit_region\n    in: {normals: split.base, "
                      "mask: scene.mask}",
                      "  painted:   # the region to smooth\n    type: load_mask\n"
                      "    params: {path: old.png}\n"
                      "  body:\n    type: edit_region\n    in: {normals: split.base, "
                      "mask: painted}")
    Image.fromarray(np.full((72, 96), 255, np.uint8)).save(recipe.parent / "old.png")
    original = recipe.read_text()
    st = open_studio(recipe, tmp_path)
    try:
        with client_of(st) as c:
            r = c.post("/api/mask", json={"name": "new.png", "node": "body", "port": "mask",
                                          "png": _painted(96, 72, (0, 0, 30, 72))})
            assert r.status_code == 200, r.text
            assert r.json()["node"] == "painted" and r.json()["added"] is False
            nodes, _ = _graph(c)
            assert "body_painted" not in nodes and "body_mask" not in nodes
            mask = st.session.result("painted", r.json()["change"]).values["mask"]
            assert mask[:, :30].all() and not mask[:, 30:].any()
            assert c.post("/api/save").status_code == 200
            assert recipe.read_text() == original.replace("{path: old.png}", "{path: new.png}")
            assert c.post("/api/undo").status_code == 200
            assert st.session.value("painted", "path") == str(recipe.parent / "old.png")
    finally:
        close_studio(st)


def test_a_load_mask_read_elsewhere_too_is_left_alone(tmp_path):
    from tests.studio.conftest import client_of, close_studio, open_studio

    recipe = _variant(tmp_path, "  body:\n    type: edit_region\n    in: {normals: split.base, "
                      "mask: scene.mask}",
                      "  shared: {type: load_mask, params: {path: old.png}}\n"
                      "  body:\n    type: edit_region\n    in: {normals: split.base, "
                      "mask: shared}")
    text = recipe.read_text().replace("in: {gradient: grad, mask: scene.mask}",
                                      "in: {gradient: grad, mask: shared}")
    recipe.write_text(text)
    Image.fromarray(np.full((72, 96), 255, np.uint8)).save(recipe.parent / "old.png")
    st = open_studio(recipe, tmp_path)
    try:
        with client_of(st) as c:
            r = c.post("/api/mask", json={"name": "new.png", "node": "body", "port": "mask",
                                          "png": _painted(96, 72, (0, 0, 30, 72))})
            assert r.json()["added"] is True and r.json()["node"] == "body_mask"
            nodes, _ = _graph(c)
            assert _source(nodes, "relief", "mask") == {"node": "shared", "port": "mask"}
            path = next(p for p in nodes["shared"]["params"] if p["name"] == "path")
            assert path["value"] == "old.png"
            assert c.post("/api/save").status_code == 200
            saved = recipe.read_text()
            # the new node is written in the style of the node it precedes (block here)
            assert saved == text.replace(
                "  body:\n", "  body_mask:\n    type: load_mask\n    params: {path: new.png}\n"
                "  body:\n").replace("in: {normals: split.base, mask: shared}",
                                     "in: {normals: split.base, mask: body_mask}")
    finally:
        close_studio(st)


def test_painted_strokes_give_sketch_to_base_white_strokes_and_a_dome(tmp_path):
    """A closed stroke painted for sketch_to_base (whose sketch comes from the sketch node)
    reaches it as true on the strokes, and the integrated base is a dome inside it."""
    from PIL import ImageDraw

    from nodes.photo import sketch_to_base
    from tests.studio.conftest import client_of, close_studio, open_studio

    folder = tmp_path / "work"
    folder.mkdir()
    recipe = folder / "sketch.yaml"
    recipe.write_text("version: 1\nnodes:\n"
                      "  photo: {type: sample_image, params: {name: gourd, size: 96}}\n"
                      "  strokes: {type: sketch, in: {image: photo}}\n"
                      "  base: {type: sketch_to_base, in: {sketch: strokes}}\n"
                      "  grad: {type: gradient, in: {normals: base}}\n"
                      "  relief: {type: solve, in: {gradient: grad}}\n")
    st = open_studio(recipe, tmp_path)
    try:
        with client_of(st) as c:
            resp = c.get("/api/preview?node=base")
            w, h = map(int, resp.headers["x-relief-size"].split())
            im = Image.new("RGBA", (w, h), (0, 0, 0, 0))  # as the page's brush paints
            cx, cy, radius = w / 2, h / 2, min(w, h) * 0.3
            ImageDraw.Draw(im).ellipse([cx - radius, cy - radius, cx + radius, cy + radius],
                                       outline=(255, 255, 255, 255), width=3)
            buf = io.BytesIO()
            im.save(buf, format="PNG")
            r = c.post("/api/mask", json={"name": "strokes.png", "node": "base",
                                          "port": "sketch",
                                          "png": base64.b64encode(buf.getvalue()).decode()})
            assert r.status_code == 200, r.text
            assert r.json()["node"] == "base_sketch" and r.json()["replaced"] == "strokes"
            n = r.json()["change"]
            ring = np.asarray(im)[:, :, 3] > 127
            got = st.session.result("base_sketch", n).values["mask"]
            assert got.dtype == bool and np.array_equal(got, ring)  # white = strokes
            normals = st.session.result("base", n).values["normals"]
            assert np.array_equal(normals, sketch_to_base(ring))  # the node's defaults
            z = st.session.result("relief", n).values["height"]
    finally:
        close_studio(st)
    yy, xx = np.mgrid[:h, :w]
    r = np.hypot(xx + 0.5 - cx, yy + 0.5 - cy)
    bands = [z[(r >= a) & (r < a + 3)].mean() for a in range(0, int(radius) - 3, 3)]
    assert all(a > b for a, b in zip(bands, bands[1:])), bands  # falls toward the stroke
    assert bands[0] - bands[-1] > 3.0  # pixel units: a real dome, not noise


def test_painted_mask_requests_are_checked(client, recipe):
    data = _painted(96, 72, (0, 0, 10, 10))
    cases = [({"name": "x.png", "node": "body", "port": "normals"}, "no input 'normals' of type"),
             ({"name": "x.png", "node": "bodyy", "port": "mask"}, "did you mean 'body'"),
             ({"name": "x.png", "node": "body"}, "not load_mask"),
             ({"name": "x.png", "node": "look", "port": "mask"}, "it has no mask input"),
             ({"name": "x.png", "node": "body", "port": ["mask"]}, "no input"),
             ({"name": "a" * 120 + ".png"}, "at most 100"),
             ({"name": "../x.png"}, "file name"),
             ({"name": "sub/x.png"}, "file name"),
             ({"name": "x\x00.png"}, "file name"),
             ({"name": ".x.png"}, "file name"),
             ({"name": 5}, "file name")]
    for body, words in cases:
        got = _one_line_error(client.post("/api/mask", json={"png": data, **body}), 400)
        assert words in got["error"], (body, got)
    assert sorted(p.name for p in recipe.parent.iterdir()) == ["small.yaml"]  # nothing written
    assert client.get("/api/status").json()["change"] == 0


def test_painting_the_same_input_again_reuses_the_node_it_added(client, studio, recipe):
    from tests.studio.conftest import RECIPE

    h, w = studio.session.result("scene").values["mask"].shape
    first = client.post("/api/mask", json={"name": "one.png", "node": "body", "port": "mask",
                                           "png": _painted(w, h, (0, 0, 20, h))}).json()
    second = client.post("/api/mask", json={"name": "two.png", "node": "body", "port": "mask",
                                            "png": _painted(w, h, (0, 0, 60, h))}).json()
    assert first["added"] and first["node"] == "body_mask"
    assert second == {"saved": "two.png", "path": str(recipe.parent / "two.png"),
                      "node": "body_mask", "wired": "body.mask", "added": False,
                      "change": 2}
    assert studio.session.result("body_mask", 2).values["mask"][:, :60].all()
    assert client.post("/api/save").status_code == 200
    assert recipe.read_text() == RECIPE.replace(
        "  body:\n", "  body_mask:\n    type: load_mask\n    params: {path: two.png}\n  body:\n"
    ).replace("mask: scene.mask}\n    params: {op: smooth", "mask: body_mask}\n    params: "
              "{op: smooth")
    assert client.post("/api/undo").status_code == 200  # the second painting only
    assert studio.session.value("body_mask", "path") == str(recipe.parent / "one.png")


def test_a_new_loader_gets_an_id_no_node_has(tmp_path):
    from tests.studio.conftest import client_of, close_studio, open_studio

    recipe = _variant(tmp_path, "  look:\n", "  body_mask: {type: shade, in: {height: relief}}\n"
                      "  look:\n")
    st = open_studio(recipe, tmp_path)
    try:
        with client_of(st) as c:
            h, w = st.session.result("scene").values["mask"].shape
            r = c.post("/api/mask", json={"name": "m.png", "node": "body", "port": "mask",
                                          "png": _painted(w, h, (0, 0, 20, h))})
            assert r.json()["node"] == "body_mask_2" and r.json()["added"]
            nodes, _ = _graph(c)
            assert nodes["body_mask"]["type"] == "shade"
            assert _source(nodes, "body", "mask") == {"node": "body_mask_2", "port": "mask"}
    finally:
        close_studio(st)


def test_painted_pictures_too_large_or_broken_are_refused_before_decoding(client, studio,
                                                                         recipe):
    studio.session.max_pixels = 500
    got = _one_line_error(client.post("/api/mask", json={"name": "big.png",
                                                         "png": _painted(30, 20, (0, 0, 1, 1))}),
                          400)
    assert "30x20 pixels, over the limit of 500" in got["error"]
    broken = base64.b64encode(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40).decode()
    got = _one_line_error(client.post("/api/mask", json={"name": "bad.png", "png": broken}), 400)
    assert "not a readable PNG" in got["error"]
    assert not (recipe.parent / "big.png").exists() and not (recipe.parent / "bad.png").exists()


# -- edge cases: every one a 4xx with one line, nothing written --------------------------------

def test_a_chunked_body_is_counted_as_it_arrives(client, monkeypatch):
    import studio.server as server

    monkeypatch.setattr(server, "MAX_BODY", 1 << 20)

    def chunks():  # no Content-Length: sent chunked
        for _ in range(40):
            yield b"x" * (64 << 10)

    body = _one_line_error(client.post("/api/mask", content=chunks()), 413)
    assert "larger than" in body["error"]
    ok = client.post("/api/set", json={"node": "relief", "param": "lambda", "value": 0.1})
    assert ok.status_code == 200  # a small body still passes


@pytest.mark.parametrize("name", ["x\u0000.yaml", "y" * 300 + ".yaml", "nul\n.yaml",
                                  "ok.yaml\n", "../up.yaml", ".hidden.yaml", "a/b.yaml", 7])
def test_save_as_odd_names_is_a_400(client, recipe, name):
    before = sorted(p.name for p in recipe.parent.iterdir())
    body = _one_line_error(client.post("/api/save", json={"path": name}), 400)
    assert "file name" in body["error"] and len(body["error"]) < 300
    assert sorted(p.name for p in recipe.parent.iterdir()) == before


@pytest.mark.parametrize("name", ["x.png\n", "nul\n.png", "a" * 120 + ".png"])
def test_mask_names_are_matched_whole(client, recipe, name):
    png = base64.b64encode(_png_bytes(np.ones((4, 4), bool))).decode()
    before = sorted(p.name for p in recipe.parent.iterdir())
    _one_line_error(client.post("/api/mask", json={"name": name, "png": png}), 400)
    assert sorted(p.name for p in recipe.parent.iterdir()) == before


@pytest.mark.parametrize("depth, words", [(200, "nested more than"), (1000, "nested"),
                                          (100_000, "nested too deeply")])
def test_a_value_nested_deep_is_a_400(client, studio, depth, words):
    text = ('{"node": "body", "param": "region", "value": ' + "[" * depth + "]" * depth + "}")
    body = _one_line_error(client.post("/api/set", content=text.encode(),
                                       headers={"Content-Type": "application/json"}), 400)
    assert words in body["error"] and studio.session.change == 0


def _png_bytes(mask):
    buf = io.BytesIO()
    Image.fromarray((np.asarray(mask) * 255).astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def test_a_huge_png_header_and_junk_bytes_get_our_own_messages(client, recipe):
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    huge = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 100000, 100000, 8, 0,
                                                              0, 0, 0)) + chunk(b"IEND", b"")
    junk = b"\x89PNG\r\n\x1a\n" + b"\x00" * 10 + b"IHDR" + b"\x00\x00\x00\x10" * 2 + b"junk" * 50
    for raw, words in ((huge, "over the limit"), (junk, "not a readable PNG")):
        body = _one_line_error(client.post("/api/mask", json={
            "name": "m.png", "png": base64.b64encode(raw).decode()}), 400)
        assert words in body["error"], body
        for leak in ("BytesIO", " at 0x", "decompression", "PIL", "Pillow"):
            assert leak not in body["error"], body
    assert not (recipe.parent / "m.png").exists()


def test_event_streams_hold_no_thread_and_are_capped(client, studio, monkeypatch):
    import threading

    import studio.server as server

    monkeypatch.setattr(server, "EVENTS_SECONDS", 0.3)
    before = threading.active_count()
    for _ in range(5):
        resp = client.get("/api/events")
        assert resp.status_code == 200 and "data:" in resp.text
    assert studio.streams == 0 and threading.active_count() <= before + 1
    studio.streams = server.MAX_STREAMS
    _one_line_error(client.get("/api/events"), 429)
    studio.streams = 0


def test_a_painted_picture_is_converted_in_bands(client, recipe, monkeypatch):
    import studio.server as server

    monkeypatch.setattr(server, "MASK_ROWS", 7)  # several bands, one partial
    rng = np.random.default_rng(3)
    rgba = rng.integers(0, 256, (45, 31, 4), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(rgba, mode="RGBA").save(buf, format="PNG")
    resp = client.post("/api/mask", json={"name": "band.png",
                                          "png": base64.b64encode(buf.getvalue()).decode()})
    assert resp.status_code == 200, resp.text
    got = np.asarray(Image.open(recipe.parent / "band.png"))
    expected = ((rgba[:, :, 3] > 127) & (rgba[:, :, :3].max(axis=2) > 127)) * 255
    assert (got == expected).all()


def test_an_event_stream_is_counted_only_while_it_runs(studio):
    """A client gone before the first chunk never starts the stream: nothing to undo."""
    import asyncio

    from starlette.requests import Request

    async def gone():
        return {"type": "http.disconnect"}

    async def main():
        scope = {"type": "http", "method": "GET", "path": "/api/events", "headers": [],
                 "query_string": b""}
        unstarted = await studio.events(Request(scope, gone))
        assert studio.streams == 0
        del unstarted
        response = await studio.events(Request(scope, gone))
        body = response.body_iterator
        first = await body.__anext__()
        assert first.startswith("retry") and studio.streams == 1
        try:
            await body.__anext__()  # sees the disconnect and ends
        except StopAsyncIteration:
            pass
        assert studio.streams == 0

    asyncio.run(main())


# -- the rest of the routes: static files, faults, caches, a real server -----------------------

def test_static_files_are_served_by_name_with_their_type(client):
    from studio.server import STATIC

    for name, kind in (("app.js", "text/javascript"), ("style.css", "text/css")):
        r = client.get(f"/static/{name}")
        assert r.status_code == 200 and r.headers["content-type"].startswith(kind)
        assert r.content == (STATIC / name).read_bytes()
        assert r.headers["cache-control"] == "no-store"
    for name in ("index.html", "missing.js", "three", ".x.js"):
        body = _one_line_error(client.get(f"/static/{name}"), 404)
        assert "no such file" in body["error"]


def test_a_fault_inside_the_server_is_a_500_with_one_line(studio, monkeypatch):
    from starlette.testclient import TestClient

    from studio import previews

    def broken(*args, **kwargs):
        raise RuntimeError("boom\n  and more")

    monkeypatch.setattr(previews, "picture", broken)
    with TestClient(studio.app, base_url="http://testserver", raise_server_exceptions=False,
                    headers={"X-Relief-Token": studio.token}) as client:
        body = _one_line_error(client.get("/api/preview?node=look"), 500)
        assert body["error"] == "internal error: RuntimeError: boom and more"
        assert client.get("/api/status").status_code == 200  # and it keeps serving


def test_previews_kept_are_the_last_64(client, studio):
    with studio._png_lock:
        studio._png.update({("older", i): b"png" for i in range(63)})
    first = client.get("/api/preview?node=scene&port=mask&azimuth=10")
    assert len(studio._png) == 64 and ("older", 0) in studio._png  # 64: all kept
    assert client.get("/api/preview?node=scene&port=mask&azimuth=20").status_code == 200
    assert len(studio._png) == 64 and ("older", 0) not in studio._png  # the oldest went
    assert ("older", 1) in studio._png and [k[2] for k in list(studio._png)[-2:]] == [10.0, 20.0]
    assert client.get("/api/preview?node=scene&port=mask&azimuth=10").content == first.content


def test_meshes_kept_for_the_3d_view_are_the_most_recently_used(client, studio, monkeypatch):
    import studio.server as server
    from studio import previews

    made = []
    real = previews.glb_answer

    def counted(mesh, checked=False):
        made.append(len(mesh.faces))
        return real(mesh, checked)

    monkeypatch.setattr(previews, "glb_answer", counted)
    monkeypatch.setattr(previews, "DISPLAY_SAMPLES", 32)  # display copies of the 96 px scene
    monkeypatch.setattr(server, "GLB_KEPT", 2)
    a = client.get("/api/mesh?node=relief&after=0")  # a height's display copy
    assert "x-relief-display" in a.headers and len(made) == 1
    b = client.get("/api/mesh?node=solid&after=0")  # the mesh node's display copy
    assert "x-relief-display" in b.headers and len(made) == 2
    assert client.get("/api/mesh?node=relief&after=0").content == a.content
    assert len(made) == 2  # kept, and now the most recent
    client.get("/api/mesh?node=relief&after=0&exact=1")  # a third: the oldest (b's) goes
    assert len(made) == 3 and len(studio._glb) == 2
    assert client.get("/api/mesh?node=solid&after=0").content == b.content
    assert len(made) == 4  # made again
    monkeypatch.setattr(server, "GLB_BYTES", 1)  # over the byte budget: only the newest stays
    client.get("/api/mesh?node=solid&after=0&exact=1")
    assert len(studio._glb) == 1


def test_a_masked_solid_s_display_copy_and_heights_in_mm(tmp_path, monkeypatch):
    from studio import previews
    from tests.studio.conftest import client_of, close_studio, open_studio

    recipe = _variant(tmp_path, "in: {height: relief}\n    params: {width_mm: 40",
                      "in: {height: relief, mask: scene.mask}\n    params: {crop: mask, "
                      "width_mm: 40")
    monkeypatch.setattr(previews, "DISPLAY_SAMPLES", 32)
    st = open_studio(recipe, tmp_path)
    try:
        with client_of(st) as c:
            r = c.get("/api/mesh?node=solid&after=0")
            assert r.status_code == 200 and r.headers["x-relief-display"] == \
                "simplified to 1.2 mm"  # 40 mm / 96 px * 3
            s = st.session
            h = s.result("relief").values["height"]
            mask = s.result("scene").values["mask"]
            params = dict(next(x for x in s.snapshot().plan.steps if x.id == "solid").params)
            want, facts = previews.glb_answer(previews.relief_solid(h, mask, params, 3))
            assert r.content == want and r.headers["x-relief-triangles"] == \
                facts["X-Relief-Triangles"]
            v = c.get("/api/values?node=relief&after=0")
            assert v.status_code == 200
            assert json.loads(v.headers["x-relief-mm"]) == {"node": "solid",
                                                            "px_mm": 40 / h.shape[1]}
            data = np.frombuffer(v.content, "<f4")
            assert data.size == 2 * h.size
            zmm, _ = previews.height_mm(h, mask, params)
            np.testing.assert_array_equal(data[h.size:].reshape(h.shape), zmm)
            assert np.isnan(data[h.size:].reshape(h.shape)[~mask]).all()
            _one_line_error(c.get("/api/values?node=relief&after=x"), 400)
            _one_line_error(c.get("/api/values?node=nope"), 404)
    finally:
        close_studio(st)


def test_painted_pictures_as_data_urls_and_for_a_loader_node(tmp_path):
    from tests.studio.conftest import client_of, close_studio, open_studio

    recipe = _variant(tmp_path, "  body:\n    type: edit_region\n    in: {normals: split.base, "
                      "mask: scene.mask}",
                      "  painted:\n    type: load_mask\n    params: {path: old.png}\n"
                      "  body:\n    type: edit_region\n    in: {normals: split.base, "
                      "mask: painted}")
    Image.fromarray(np.full((72, 96), 255, np.uint8)).save(recipe.parent / "old.png")
    st = open_studio(recipe, tmp_path)
    try:
        with client_of(st) as c:
            png = _painted(96, 72, (0, 0, 40, 72))
            body = _one_line_error(c.post("/api/mask", json={"name": "x.png"}), 400)
            assert "needs 'png'" in body["error"]
            r = c.post("/api/mask", json={"name": "new.png", "node": "painted",
                                          "png": "data:image/png;base64," + png})
            assert r.status_code == 200, r.text
            assert r.json() == {"saved": "new.png", "path": str(recipe.parent / "new.png"),
                                "node": "painted", "added": False, "change": 1}
            assert st.session.value("painted", "path") == str(recipe.parent / "new.png")
            mask = st.session.result("painted", 1).values["mask"]
            assert mask[:, :40].all() and not mask[:, 40:].any()
    finally:
        close_studio(st)


def test_painted_pictures_with_no_pixels_or_damaged_data_are_refused(tmp_path):
    import struct
    import zlib

    from graph.errors import SettingError
    from studio.server import _write_mask, png_size

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    def png(w, h, idat):
        return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
                + chunk(b"IDAT", idat) + chunk(b"IEND", b""))

    assert png_size(png(7, 3, b"")) == (7, 3)
    good = png(2, 2, zlib.compress(b"\x00\xff\x00" + b"\x00\x00\xff"))
    _write_mask(tmp_path / "ok.png", good, 100)
    assert np.asarray(Image.open(tmp_path / "ok.png")).tolist() == [[255, 0], [0, 255]]
    for raw, words in ((png(0, 5, b""), "has no pixels"),
                       (png(4, 4, b"not zlib data at all"), "damaged or truncated"),
                       (png(4, 4, zlib.compress(b"\x00\x01")), "damaged or truncated"),
                       (b"\x89PNG\r\n\x1a\n" + b"\x00" * 20, "no PNG header")):
        with pytest.raises(SettingError) as e:
            _write_mask(tmp_path / "m.png", raw, 1000)
        assert words in str(e.value) and e.value.field == "png"
    assert not (tmp_path / "m.png").exists()


def test_an_export_that_fails_is_a_422_and_a_broken_preset_is_left_out(client, studio, recipe,
                                                                       tmp_path):
    (recipe.parent / "presets").mkdir()
    (recipe.parent / "presets" / "broken.yaml").write_text("params: [unclosed\n")
    names = [p["name"] for p in client.get("/api/presets").json()["presets"]]
    assert "broken" not in names and "hybrid" in names
    assert client.post("/api/export").status_code == 200
    (tmp_path / "out" / "height.npy").unlink()  # exported, then gone
    _one_line_error(client.get("/api/file?name=height.npy"), 404)
    studio.session.max_pixels = 500  # the scene's 96 x 72 picture is over it
    body = _one_line_error(client.post("/api/export"), 422)
    assert "500" in body["error"]


def test_a_real_server_on_a_socket_answers_and_stops(studio):
    import urllib.request

    from studio.server import bind_socket, serve, start_in_thread

    sock = bind_socket("127.0.0.1", 0)
    port = sock.getsockname()[1]
    assert sock.get_inheritable()
    studio.hosts, studio.port = {"127.0.0.1"}, port
    stop = start_in_thread(studio, sock, stop_after=60)
    try:
        req = urllib.request.Request(f"http://127.0.0.1:{port}/api/status",
                                     headers={"X-Relief-Token": studio.token})
        with urllib.request.urlopen(req, timeout=30) as resp:
            assert resp.status == 200 and "nodes" in json.loads(resp.read())
    finally:
        stop()
    assert studio.closing
    with pytest.raises(OSError):  # stopped: nothing listens there any more
        urllib.request.urlopen(req, timeout=5)
    studio.closing = False
    sock = bind_socket("127.0.0.1", 0)
    server = serve(studio, sock, stop_after=0.3)  # returns once stopped
    assert server.should_exit and studio.closing


def test_a_result_that_fails_or_takes_too_long_gets_its_own_status(client, studio, monkeypatch):
    import concurrent.futures

    import studio.server as server
    from graph.errors import InputDataError

    def failing(exc):
        def request(nid, after=0):
            fut = concurrent.futures.Future()
            fut.set_exception(exc)
            return fut
        return request

    monkeypatch.setattr(studio.session, "request", failing(RuntimeError("kaput\nhere")))
    body = _one_line_error(client.get("/api/preview?node=look"), 500)
    assert body["error"] == "internal error: RuntimeError: kaput here"
    monkeypatch.setattr(studio.session, "request",
                        failing(InputDataError("no good", node="look", field="height")))
    body = _one_line_error(client.get("/api/values?node=relief"), 422)
    assert body["error"] == "node 'look': height: no good" and body["node"] == "look"
    monkeypatch.setattr(studio.session, "request", lambda nid, after=0:
                        concurrent.futures.Future())  # never done
    monkeypatch.setattr(server, "PREVIEW_TIMEOUT", 0.05)
    body = _one_line_error(client.get("/api/preview?node=look"), 504)
    assert body["error"] == "the preview of 'look' took longer than 0.05 s"
    monkeypatch.undo()
    r = client.get("/api/mesh?node=solid&port=mesh&exact=1")  # the port named
    assert r.status_code == 200 and r.content == client.get("/api/mesh?node=solid&exact=1").content


def test_a_number_that_is_none_is_quoted_to_20_characters(client):
    body = _one_line_error(client.get("/api/preview?node=look&azimuth=" + "abcdefghij" * 3), 400)
    assert body["error"] == "?azimuth= must be a number, got 'abcdefghijabcdefghij'"
    body = _one_line_error(client.get("/api/preview?node=look&elevation=91"), 400)
    assert body["error"] == "?elevation= must be between 0 and 90"
