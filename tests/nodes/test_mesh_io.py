"""Mesh writers: every format read back by another library (trimesh) as the same closed solid."""

from __future__ import annotations

import json
import struct
import xml.etree.ElementTree as ET
import warnings
import zipfile

import numpy as np
import pytest
import trimesh

from graph.registry import default_registry
from nodes.mesh import build_solid, relief_mesh
from nodes.mesh_io import mesh_bytes

EXTS = ["stl", "obj", "ply", "3mf", "glb"]
META = {"recipe_hash": "9f2c01ab", "name": "owl test", "relief:params": '{"a": "<&>"}'}


@pytest.fixture(scope="module")
def solids():
    h, w = 30, 45
    yy, xx = np.mgrid[0:h, 0:w]
    mask = ((xx - 22) / 18.0) ** 2 + ((yy - 15) / 12.0) ** 2 <= 1
    z = (6 * np.exp(-((xx - 20) ** 2 + (yy - 14) ** 2) / 80.0)).astype(np.float32)
    plate = build_solid(z, width_mm=90.0, depth_mm=4.0, base_mm=2.0)
    cut = build_solid(z, mask, width_mm=90.0, depth_mm=4.0, base_mm=2.0, crop="mask")
    simp = relief_mesh(z, width_mm=90.0, depth_mm=4.0, base_mm=2.0, simplify_mm=0.05)
    return {"plate": (plate, (90.0, 60.0, 6.0)), "cut": (cut, None), "simplified": (simp, None)}


def _read(path, ext):
    if ext == "3mf":
        pytest.importorskip("lxml")  # trimesh's 3MF reader needs it
    t = trimesh.load(str(path), file_type=ext, force="mesh")
    if ext == "glb":  # glTF: metres, +y up -> back to mm, z up
        v = np.asarray(t.vertices) * 1000.0
        t = trimesh.Trimesh(np.stack([v[:, 0], -v[:, 2], v[:, 1]], 1), t.faces)
    return t


@pytest.mark.parametrize("ext", EXTS)
@pytest.mark.parametrize("which", ["plate", "cut", "simplified"])
def test_written_file_reads_back_as_the_same_solid(tmp_path, solids, ext, which):
    mesh, size = solids[which]
    w = default_registry().writer_for("mesh", ext)
    assert w is not None
    path = tmp_path / f"solid.{ext}"
    w.func(str(path), mesh, META)
    t = _read(path, ext)
    assert t.is_watertight
    assert t.is_winding_consistent
    ref = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    assert t.volume > 0
    assert t.volume == pytest.approx(ref.volume, rel=1e-5)
    assert len(t.faces) == len(mesh.faces)
    spacing = 90.0 / 45
    np.testing.assert_allclose(t.bounds, ref.bounds, atol=1e-4)
    if size is not None:
        np.testing.assert_allclose(t.extents, size, atol=spacing)
        np.testing.assert_allclose(t.extents, size, atol=1e-4)


@pytest.mark.parametrize("ext", EXTS)
def test_bytes_are_deterministic(solids, ext):
    mesh = solids["cut"][0]
    a = mesh_bytes(mesh, ext, META)
    b = mesh_bytes(mesh, ext, dict(reversed(list(META.items()))))
    assert a == b
    assert mesh_bytes(mesh, ext, {"recipe_hash": "other"}) != a  # meta is embedded


def test_stl_layout_and_outward_normals(solids):
    mesh = solids["plate"][0]
    data = mesh_bytes(mesh, "stl", META)
    assert not data.startswith(b"solid")  # never mistaken for ASCII STL
    (n,) = struct.unpack("<I", data[80:84])
    assert n == len(mesh.faces) and len(data) == 84 + 50 * n
    rec = np.frombuffer(data[84:], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                                   ("a", "<u2")]))
    v = rec["v"].astype(np.float64)
    cross = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    cross /= np.linalg.norm(cross, axis=1, keepdims=True)
    assert np.all(np.sum(cross * rec["n"], axis=1) > 0.99)
    # the bottom faces point down, the top up
    centres = v.mean(axis=1)
    assert np.all(rec["n"][centres[:, 2] == 0][:, 2] < -0.99)


def test_3mf_package_declares_millimetres(solids):
    import io

    data = mesh_bytes(solids["cut"][0], "3mf", META)
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        names = z.namelist()
        assert names == ["[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"]
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in z.infolist())
        root = ET.fromstring(z.read("3D/3dmodel.model"))
    assert root.get("unit") == "millimeter"
    ns = {"m": "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"}
    verts = root.findall(".//m:vertex", ns)
    tris = root.findall(".//m:triangle", ns)
    assert len(verts) == len(solids["cut"][0].vertices)
    assert len(tris) == len(solids["cut"][0].faces)
    metas = {m.get("name"): m.text for m in root.findall("m:metadata", ns)}
    assert metas["rg:recipe_hash"] == "9f2c01ab"
    assert metas["rg:relief_params"] == '{"a": "<&>"}'  # engine keys hold a colon


def test_glb_structure_and_meta(solids):
    data = mesh_bytes(solids["plate"][0], "glb", META)
    magic, version, total = struct.unpack("<III", data[:12])
    assert magic == 0x46546C67 and version == 2 and total == len(data)
    jlen, jtype = struct.unpack("<II", data[12:20])
    doc = json.loads(data[20:20 + jlen])
    assert doc["asset"]["version"] == "2.0"
    assert doc["asset"]["extras"]["recipe_hash"] == "9f2c01ab"
    acc = doc["accessors"][0]
    assert acc["max"][1] == pytest.approx(0.006, abs=1e-6)  # 6 mm high, +y up, in metres


def test_obj_and_ply_carry_meta_as_comments(solids):
    mesh = solids["plate"][0]
    assert b"# recipe_hash: 9f2c01ab" in mesh_bytes(mesh, "obj", META)
    assert b"comment recipe_hash: 9f2c01ab" in mesh_bytes(mesh, "ply", META)
    # newlines in meta cannot break the headers
    assert b"comment a: a b\n" in mesh_bytes(mesh, "ply", {"a": "a\nb"})


def test_obj_numbers_match_printf_formatting():
    from graph.types import Mesh

    rng = np.random.default_rng(2)
    v = rng.normal(scale=300.0, size=(50, 3))
    f = rng.integers(0, 50, size=(40, 3))
    text = mesh_bytes(Mesh(v, f), "obj").decode()
    vlines = [ln for ln in text.splitlines() if ln.startswith("v ")]
    flines = [ln for ln in text.splitlines() if ln.startswith("f ")]
    assert vlines == ["v %.6f %.6f %.6f" % tuple(row) for row in v]
    assert flines == ["f %d %d %d" % tuple(row + 1) for row in f]
    # the one difference: a negative number that rounds to zero loses its sign
    tiny = np.array([[-1e-9, -4.9e-7, -5.1e-7], [-1.4e-6, 2e-7, -3e-7]])
    text = mesh_bytes(Mesh(tiny, np.zeros((0, 3), int)), "obj").decode()
    vlines = [ln for ln in text.splitlines() if ln.startswith("v ")]
    printf = ["v %.6f %.6f %.6f" % tuple(row) for row in tiny]
    assert printf == ["v -0.000000 -0.000000 -0.000001", "v -0.000001 0.000000 -0.000000"]
    assert vlines == ["v 0.000000 0.000000 -0.000001", "v -0.000001 0.000000 0.000000"]


def test_a_degenerate_triangle_gets_a_zero_normal_not_nan():
    from graph.types import Mesh

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], float)
    mesh = Mesh(v, np.array([[0, 1, 2], [0, 1, 3]]))  # the second has no area
    data = mesh_bytes(mesh, "stl")
    rec = np.frombuffer(data[84:], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                                   ("a", "<u2")]))
    np.testing.assert_array_equal(rec["n"], [[0, 0, 1], [0, 0, 0]])
    assert np.all(rec["a"] == 0)


def test_glb_chunks_are_aligned_and_views_typed(solids):
    """glTF 2.0: both chunks padded to 4 bytes (JSON with spaces, BIN with zeros), the vertex
    view an ARRAY_BUFFER (34962), the index view an ELEMENT_ARRAY_BUFFER (34963)."""
    for mesh in (solids["plate"][0], solids["cut"][0]):
        data = mesh_bytes(mesh, "glb", {"k": "v" * 5})
        jlen, jtype = struct.unpack("<II", data[12:20])
        assert jtype == 0x4E4F534A and jlen % 4 == 0
        js = data[20:20 + jlen]
        assert js == js.rstrip() + b" " * (len(js) - len(js.rstrip()))
        doc = json.loads(js)
        blen, btype = struct.unpack("<II", data[20 + jlen:28 + jlen])
        assert btype == 0x004E4942 and blen % 4 == 0 and 28 + jlen + blen == len(data)
        views = doc["bufferViews"]
        assert [v["target"] for v in views] == [34962, 34963]
        nv, nf = len(mesh.vertices), len(mesh.faces)
        assert views[0] == {"buffer": 0, "byteOffset": 0, "byteLength": 12 * nv, "target": 34962}
        assert views[1]["byteOffset"] == 12 * nv and views[1]["byteLength"] == 12 * nf
        assert doc["buffers"] == [{"byteLength": blen}]
        acc = doc["accessors"]
        assert acc[0]["count"] == nv and acc[1]["count"] == 3 * nf
        assert acc[0]["componentType"] == 5126 and acc[1]["componentType"] == 5125
        blob = data[28 + jlen:]
        pos = np.frombuffer(blob[:12 * nv], "<f4").reshape(-1, 3)
        v = mesh.vertices
        np.testing.assert_allclose(pos, np.stack([v[:, 0], v[:, 2], -v[:, 1]], 1) / 1000.0,
                                   rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(acc[0]["min"], pos.min(axis=0), rtol=1e-6)
        np.testing.assert_allclose(acc[0]["max"], pos.max(axis=0), rtol=1e-6)
        idx = np.frombuffer(blob[12 * nv:12 * nv + 12 * nf], "<u4").reshape(-1, 3)
        assert np.array_equal(idx, mesh.faces)
        assert doc["asset"]["extras"]["k"] == "v" * 5


def test_a_mesh_writer_is_fingerprinted_as_its_encoder_not_the_whole_module():
    """Editing the mesh reader must not count as a change of every mesh writer (which would
    rewrite every mesh output on the next run)."""
    from graph.cache.keys import code_units
    from graph.registry import default_registry

    for ext in ("stl", "obj", "ply", "3mf", "glb"):
        func = default_registry().writer_for("mesh", ext).func
        units = code_units(func.__module__, func.__qualname__)
        assert ("nodes.mesh_io", "load_mesh") not in units, ext
        assert ("nodes.mesh_io", f"{ext}_bytes") in units or any(
            name.endswith("_bytes") for _, name in units), ext


_PLY_HEAD = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
             "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
             "end_header\n")


@pytest.mark.parametrize("body, says", [
    ("0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "bad.ply: malformed face list"),  # a missing vertex
    ("0 0 0\n1 0 zz\n", "cannot read mesh bad.ply: ValueError"),  # not numbers, cut short
])
def test_a_damaged_mesh_file_is_one_line_naming_it(tmp_path, body, says):
    from graph.errors import InputFileError
    from nodes.mesh_io import load_mesh

    path = tmp_path / "bad.ply"
    path.write_text(_PLY_HEAD + body)
    with pytest.raises(InputFileError) as e:
        load_mesh(path)
    assert says in str(e.value) and "\n" not in str(e.value) and e.value.field == "path"
    assert str(tmp_path) not in str(e.value)  # the file's name, not its whole path


def _tetra_stl():
    from graph.types import Mesh
    from nodes.mesh_io import stl_bytes

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return stl_bytes(Mesh(v, f))


def _refusal(path):
    from graph.errors import InputFileError
    from nodes.mesh_io import load_mesh

    with pytest.raises(InputFileError) as e:
        load_mesh(path)
    msg = str(e.value)
    assert "\n" not in msg and e.value.field == "path" and str(path.parent) not in msg
    assert msg.startswith("path: ")  # the param it names, then the message
    return msg[len("path: "):]


def test_binary_headers_that_promise_what_the_file_cannot_hold_are_refused(tmp_path):
    from nodes.mesh_io import load_mesh

    stl = _tetra_stl()
    assert len(stl) == 84 + 50 * 4
    whole = tmp_path / "t.stl"
    whole.write_bytes(stl)
    v, f = load_mesh(whole, to_view=False)
    assert f.shape == (4, 3) and np.ptp(v, axis=0).tolist() == [1.0, 1.0, 1.0]
    cut = tmp_path / "cut.stl"
    cut.write_bytes(stl[:-10])
    assert _refusal(cut) == ("cut.stl: truncated binary STL: its header declares 4 triangles "
                             "(284 bytes), the file has 274 bytes")
    tiny = tmp_path / "tiny.stl"
    tiny.write_bytes(b"\x01" * 50)
    assert _refusal(tiny) == "tiny.stl: a binary STL needs at least 84 bytes, the file has 50"
    empty_ascii = tmp_path / "a.stl"
    empty_ascii.write_bytes(b"solid a\nendsolid a\n")  # ASCII, shorter than a binary header
    assert _refusal(empty_ascii) == "a.stl holds no triangles"
    glb = tmp_path / "m.glb"
    glb.write_bytes(b"glTF" + struct.pack("<II", 2, 500) + b"\0" * 88)
    assert _refusal(glb) == ("m.glb: the GLB header declares 500 bytes, the file has 100 "
                             "(truncated or damaged)")
    glb.write_bytes(b"glTf" + struct.pack("<II", 2, 100) + b"\0" * 88)
    assert _refusal(glb) == "m.glb: not a GLB file (no glTF header)"
    glb.write_bytes(b"glTF" + b"\0" * 6)
    assert _refusal(glb) == "m.glb: not a GLB file (no glTF header)"


def test_off_files_declaring_more_than_they_hold_are_refused(tmp_path):
    from nodes.mesh_io import load_mesh

    body = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"
    ok = tmp_path / "ok.off"
    ok.write_text("# a comment first\nOFF # the keyword\n4 4 6\n" + body)
    v, f = load_mesh(ok, to_view=False)
    assert len(v) == 4 and len(f) == 4
    big = tmp_path / "big.off"
    big.write_text("OFF\n1000 2000 0\n" + body)
    size = big.stat().st_size
    assert _refusal(big) == (f"big.off: truncated OFF: it declares 1000 vertices and 2000 "
                             f"faces, more than {size} bytes can list")
    short = tmp_path / "short.off"
    short.write_text("OFF\n4 5 6\n" + body)  # one face fewer than declared
    assert _refusal(short) == ("short.off: truncated OFF: it declares 4 vertices and 5 faces, "
                               "and holds 4 and 4")


@pytest.mark.parametrize("verts, says", [
    ("v 0 0 0\nv 1 0 nan\nv 0 1 0\n", "t.obj: some vertex coordinates are not finite"),
    ("v 2 2 2\nv 2 2 2\nv 2 2 2\n", "t.obj: every vertex is at the same point"),
    ("v -1e308 0 0\nv 1e308 0 0\nv 0 1 0\n", "t.obj: the model is too large to measure"),
])
def test_vertices_no_view_can_use_are_refused(tmp_path, verts, says):
    path = tmp_path / "t.obj"
    path.write_text(verts + "f 1 2 3\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the one line only: no numpy warning beside it
        assert _refusal(path) == says


def test_a_model_of_extreme_size_is_brought_near_1_by_a_power_of_two(tmp_path):
    from nodes.mesh_io import load_mesh

    for scale in (1e-35, 1e33):
        path = tmp_path / "t.obj"
        path.write_text(f"v 0 0 0\nv {3 * scale!r} 0 0\nv 0 {scale!r} {2 * scale!r}\n"
                        "f 1 2 3\n")
        raw, _ = load_mesh(path, to_view=False)
        assert np.ptp(raw, axis=0).max() == pytest.approx(3 * scale)
        v, _ = load_mesh(path)
        extent = np.ptp(v, axis=0)
        assert 0.5 <= extent.max() < 1.0  # extent * 2**k
        k = np.log2(extent.max() / (3 * scale))
        assert k == round(k)
        np.testing.assert_allclose(v, (raw - (raw.max(0) + raw.min(0)) / 2) * 2.0 ** k,
                                   rtol=1e-15, atol=0)
    path.write_text("v 0 0 0\nv 3 0 0\nv 0 1 2\nf 1 2 3\n")  # an ordinary size: as it is
    v, _ = load_mesh(path)
    assert v.tolist() == [[0, 0, 0], [3, 0, 0], [0, 1, 2]]
