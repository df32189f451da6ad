"""render_mesh against an independent ray caster, on the real scans of ../shared/data/meshes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from graph.errors import InputDataError, InputFileError
from nodes.mesh_io import load_mesh
from nodes.render_mesh import UP_AXES, render_mesh, render_mesh_node, view_rotation

# ---------------------------------------------------------------------------------------------
# Independent references written here


def rot_x(deg):
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def rot_y(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def rot_z(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


# The documented up mappings, as the smallest rotation taking the axis to +y.
UP = {"y": np.eye(3), "z": rot_x(-90), "-z": rot_x(90), "x": rot_z(90), "-x": rot_z(-90),
      "-y": rot_z(180)}


def expected_rotation(up, yaw, pitch, roll):
    return rot_z(roll) @ rot_x(pitch) @ rot_y(yaw) @ UP[up]


def expected_frame(vertices, faces, rot, size, margin):
    """The documented framing: the projected box of the used vertices, margin * larger side
    on every side, ``size`` columns, rows from the aspect, centred vertically."""
    p = vertices[np.unique(faces)] @ rot.T
    lo, hi = p.min(axis=0), p.max(axis=0)
    w, h = hi[0] - lo[0], hi[1] - lo[1]
    pad = margin * max(w, h)
    s = size / (w + 2 * pad)
    rows = max(1, round((h + 2 * pad) * s))
    return s, lo[0] - pad, 0.5 * (lo[1] + hi[1]) + rows / (2 * s), rows


def ray_cast(vertices, faces, origins, direction):
    """Nearest hit of each ray (Moller-Trumbore, both sides): (t, face, u, v), face -1 = miss.

    Candidate triangles of a ray are those whose bounding sphere the ray's line meets."""
    v0 = vertices[faces[:, 0]]
    e1 = vertices[faces[:, 1]] - v0
    e2 = vertices[faces[:, 2]] - v0
    centre = (v0 + vertices[faces[:, 1]] + vertices[faces[:, 2]]) / 3
    radius = np.max([np.linalg.norm(vertices[faces[:, k]] - centre, axis=1) for k in range(3)],
                    axis=0) * (1 + 1e-9)
    # Candidates by a k-d tree over the centres projected along the rays' direction.
    basis = np.linalg.svd(direction[None, :])[2][1:]  # two unit vectors orthogonal to it
    tree = cKDTree(centre @ basis.T)
    near = tree.query_ball_point(origins @ basis.T, radius.max())
    n = len(origins)
    out = (np.full(n, np.inf), np.full(n, -1), np.zeros(n), np.zeros(n))
    for r, o in enumerate(origins):
        cand = np.asarray(near[r], dtype=np.int64)
        cand = cand[np.linalg.norm(np.cross(centre[cand] - o, direction), axis=1) <= radius[cand]]
        a, b, c = v0[cand], e1[cand], e2[cand]
        pvec = np.cross(direction, c)
        det = np.einsum("fc,fc->f", b, pvec)
        ok = np.abs(det) > 1e-18
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tvec = o - a
        u = np.einsum("fc,fc->f", tvec, pvec) * inv
        qvec = np.cross(tvec, b)
        v = (qvec @ direction) * inv
        t = np.einsum("fc,fc->f", qvec, c) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        if hit.any():
            k = np.flatnonzero(hit)[np.argmin(t[hit])]
            out[0][r], out[1][r], out[2][r], out[3][r] = t[k], cand[k], u[k], v[k]
    return out


def sample_pixels(shape, n, seed):
    rng = np.random.default_rng(seed)
    return rng.integers(0, shape[0], n), rng.integers(0, shape[1], n)


def angle_deg(a, b):
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1)))


def reference(vertices, faces, rot, size, margin, ii, jj, vertex_normals=None):
    """Cast rays through pixel centres (ii, jj) in MODEL space; return hit mask, view depth in
    pixel units and the normals facing the viewer (flat, or interpolated ``vertex_normals``)."""
    s, x0, y_top, rows = expected_frame(vertices, faces, rot, size, margin)
    xv = x0 + (jj + 0.5) / s
    yv = y_top - (ii + 0.5) / s
    zfar = (vertices @ rot.T)[:, 2].max() + 1.0
    origins = np.stack([xv, yv, np.full_like(xv, zfar)], axis=1) @ rot  # view -> model
    direction = rot.T @ np.array([0.0, 0.0, -1.0])
    t, f, u, v = ray_cast(vertices, faces, origins, direction)
    hit = f >= 0
    depth = (zfar - t) * s
    fn = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                  vertices[faces[:, 2]] - vertices[faces[:, 0]]) @ rot.T
    nf = fn[np.maximum(f, 0)]
    sign = np.where(nf[:, 2] < 0, -1.0, 1.0)[:, None]
    if vertex_normals is None:
        n = nf * sign
    else:
        vn = vertex_normals @ rot.T
        tri = faces[np.maximum(f, 0)]
        n = ((1 - u - v)[:, None] * vn[tri[:, 0]] + u[:, None] * vn[tri[:, 1]]
             + v[:, None] * vn[tri[:, 2]]) * sign
        n[:, 2] = np.maximum(n[:, 2], 0)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    return hit, depth, n, (s, x0, y_top, rows)


@pytest.fixture(scope="module")
def meshes(shared_data):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = load_mesh(shared_data / "meshes" / f"{name}.obj")
        return cache[name]

    return get


# ---------------------------------------------------------------------------------------------
# Conventions


def test_view_rotation_matches_documented_axes():
    ex, ey, ez = np.eye(3)
    for up, axis in zip(("y", "z", "x", "-x", "-y", "-z"), (ey, ez, ex, -ex, -ey, -ez)):
        np.testing.assert_allclose(view_rotation(up) @ axis, ey, atol=1e-12)
        np.testing.assert_allclose(view_rotation(up), UP[up], atol=1e-12)
    np.testing.assert_allclose(view_rotation("y", yaw=90) @ ez, ex, atol=1e-12)  # front -> right
    np.testing.assert_allclose(view_rotation("y", pitch=90) @ ey, ez, atol=1e-12)  # top -> viewer
    np.testing.assert_allclose(view_rotation("y", roll=90) @ ex, ey, atol=1e-12)  # ccw
    for args in [("z", 30, -20, 10), ("-x", 200, 45, -70)]:
        np.testing.assert_allclose(view_rotation(*args), expected_rotation(*args), atol=1e-12)


def test_output_invariants_and_framing(meshes):
    v, f = meshes("lionstatue")
    r = render_mesh(v, f, size=160, margin=0.1)
    s, x0, y_top, rows = expected_frame(v, f, np.eye(3), 160, 0.1)
    assert r.mask.shape == r.height.shape == (rows, 160) and r.normals.shape == (rows, 160, 3)
    assert r.normals.dtype == np.float32 and r.height.dtype == np.float32
    assert r.view.scale == pytest.approx(s) and r.view.x0 == pytest.approx(x0)
    assert r.view.y_top == pytest.approx(y_top)
    n = r.normals[r.mask]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert (n[:, 2] >= 0).all()
    assert not r.normals[~r.mask].any() and not r.height[~r.mask].any()
    assert r.height[r.mask].min() == 0.0 and np.isfinite(r.height).all()
    # The margin: the object's extent sits pad pixels inside the picture on the wider axis.
    cols = np.flatnonzero(r.mask.any(axis=0))
    rws = np.flatnonzero(r.mask.any(axis=1))
    pad = 0.1 * max(cols[-1] - cols[0], rws[-1] - rws[0]) / 1.0
    assert abs(rws[0] - pad) <= 0.1 * pad + 2 and abs(rows - 1 - rws[-1] - pad) <= 0.1 * pad + 2


# ---------------------------------------------------------------------------------------------
# Against the ray caster


@pytest.mark.parametrize("name,size,view", [
    ("spot", 160, ("y", 0, 0, 0)),
    ("spot", 128, ("z", 30, -20, 10)),
    ("hand_closed", 128, ("y", 180, 0, 0)),
    ("lionstatue", 192, ("y", 0, 0, 0)),  # inconsistent winding, holes
    ("lionstatue", 128, ("-x", 70, 25, -40)),
])
def test_flat_normals_depth_and_mask_match_ray_casting(meshes, name, size, view):
    v, f = meshes(name)
    r = render_mesh(v, f, size=size, up=view[0], yaw=view[1], pitch=view[2], roll=view[3],
                    smooth=False)
    rot = expected_rotation(*view)
    ii, jj = sample_pixels(r.mask.shape, 400, seed=size)
    hit, depth, n, _ = reference(v, f, rot, size, 0.05, ii, jj)
    assert (hit == r.mask[ii, jj]).mean() >= 0.995  # only exact edge ties may differ
    both = hit & r.mask[ii, jj]
    assert both.sum() > 100
    ang = angle_deg(r.normals[ii, jj][both], n[both])
    assert np.mean(ang < 0.05) >= 0.98  # two faces tie only on a shared edge
    # Height is the view depth in pixel units up to the one offset that puts its minimum at 0.
    offset = depth[both] - r.height[ii, jj][both]
    assert np.median(np.abs(offset - np.median(offset))) < 1e-3
    assert np.mean(np.abs(offset - np.median(offset)) < 1e-2) >= 0.98


def test_smooth_normals_match_interpolated_vertex_normals(meshes):
    v, f = meshes("armadillo")  # watertight, consistently wound
    ref = trimesh.Trimesh(v, f, process=True)  # welded; angle-weighted vertex normals
    r = render_mesh(v, f, size=160, yaw=-35, crease=180)
    ii, jj = sample_pixels(r.mask.shape, 300, seed=3)
    hit, _, n, _ = reference(ref.vertices, ref.faces, rot_y(-35), 160, 0.05, ii, jj,
                             vertex_normals=np.asarray(ref.vertex_normals))
    both = hit & r.mask[ii, jj]
    ang = angle_deg(r.normals[ii, jj][both], n[both])
    assert np.median(ang) < 0.1 and np.mean(ang < 1.0) >= 0.97


def test_scan_defects_do_not_change_the_picture(meshes):
    """Duplicate vertices and random winding flips render exactly like the clean mesh; a hole
    shows the inside with normals facing the viewer."""
    v, f = meshes("spot")
    rng = np.random.default_rng(0)
    soup_v = v[f].reshape(-1, 3)  # every face its own three vertices
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    flip = rng.random(len(f)) < 0.3
    soup_f[flip] = soup_f[flip][:, ::-1]
    for smooth in (False, True):
        a = render_mesh(v, f, size=160, smooth=smooth)
        b = render_mesh(soup_v, soup_f, size=160, smooth=smooth)
        assert (a.mask == b.mask).all()
        np.testing.assert_allclose(a.normals, b.normals, atol=1e-5)
        np.testing.assert_allclose(a.height, b.height, atol=1e-4)
    # A hole: drop a patch of faces facing the viewer; we then see faces from behind.
    centre = v[f].mean(axis=1)
    holed = f[np.linalg.norm(centre[:, :2] - np.array([0.0, 0.2]), axis=1) > 0.15]
    r = render_mesh(v, holed, size=160, smooth=False)
    ii, jj = np.nonzero(r.mask)
    fid = r.face[ii, jj]
    assert (r.normals[ii, jj, 2] >= 0).all()
    hit, depth, n, _ = reference(v, holed, np.eye(3), 160, 0.05, ii[::7], jj[::7])
    both = hit & r.mask[ii[::7], jj[::7]]
    assert np.mean(angle_deg(r.normals[ii[::7], jj[::7]][both], n[both]) < 0.05) >= 0.98
    assert len(np.unique(fid)) > 100


@pytest.mark.parametrize("name,size,smooth,median,p90", [
    # Faces much larger than pixels: the height is exactly the faceted surface of flat normals.
    ("spot", 512, False, 0.05, 3.0),
    # Faces about a pixel: interpolated normals agree with the height's to a degree or two (they
    # differ by the mesh's faceting, which the height keeps).
    ("stanford-bunny", 128, True, 1.5, 4.0),
    ("lionstatue", 128, True, 2.5, 6.0),
])
def test_height_and_normals_agree(meshes, name, size, smooth, median, p90):
    v, f = meshes(name)
    r = render_mesh(v, f, size=size, smooth=smooth)
    z = r.height.astype(np.float64)
    m = r.mask
    inner = np.zeros_like(m)
    inner[1:-1, 1:-1] = (m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
                         & m[:-2, :-2] & m[:-2, 2:] & m[2:, :-2] & m[2:, 2:])
    dzdx = np.zeros_like(z)
    dzdy = np.zeros_like(z)
    dzdx[:, 1:-1] = (z[:, 2:] - z[:, :-2]) / 2
    dzdy[1:-1] = (z[:-2] - z[2:]) / 2  # y is up: toward row 0
    # Away from depth discontinuities (self-occlusion) and creases: small second differences.
    d2 = np.zeros_like(z)
    d2[1:-1, 1:-1] = np.maximum(np.abs(z[1:-1, 2:] - 2 * z[1:-1, 1:-1] + z[1:-1, :-2]),
                                np.abs(z[2:, 1:-1] - 2 * z[1:-1, 1:-1] + z[:-2, 1:-1]))
    keep = inner & (d2 < 0.5)
    assert keep.sum() > 0.5 * m.sum()
    nh = np.stack([-dzdx, -dzdy, np.ones_like(z)], axis=-1)[keep]
    ang = angle_deg(nh, r.normals[keep].astype(np.float64))
    assert np.median(ang) < median and np.percentile(ang, 90) < p90


# ---------------------------------------------------------------------------------------------
# Up axis and rotations


def test_up_axis_maps_the_named_axis_to_the_picture_up(meshes):
    v, f = meshes("spot")
    base = render_mesh(v, f, size=128)
    for up in UP_AXES:
        # A copy of the model whose `up` axis is the original's +y.
        moved = v @ UP[up]  # row vectors: p_moved = UP[up]^T p, so UP[up] p_moved = p
        r = render_mesh(moved, f, size=128, up=up)
        assert r.mask.shape == base.mask.shape
        assert (r.mask == base.mask).mean() > 0.999, up
        np.testing.assert_allclose(r.normals[base.mask & r.mask], base.normals[base.mask & r.mask],
                                   atol=1e-4)


def test_yaw_180_shows_the_back(meshes):
    v, f = meshes("hand_closed")
    front = render_mesh(v, f, size=160)
    back = render_mesh(v, f, size=160, yaw=180)
    assert back.mask.shape == front.mask.shape
    assert (back.mask == front.mask[:, ::-1]).mean() > 0.998  # the silhouette is mirrored
    both = front.mask & back.mask[:, ::-1]
    # Depth order reverses: in model z the back surface lies behind the front one everywhere.
    z_front = front.height[both] / front.view.scale + front.view.z0
    z_back = -(back.height[:, ::-1][both] / back.view.scale + back.view.z0)
    assert (z_front >= z_back - 1e-9).all()
    assert np.mean(z_front - z_back > 1e-3) > 0.95
    # Normals of the back face away from the model's viewer: model nz = -(view nz) <= 0.
    assert (back.normals[:, ::-1][both][:, 2] >= 0).all()
    nx_back_model = -back.normals[:, ::-1][both][:, 0]
    nx_front = front.normals[both][:, 0]
    assert not np.allclose(nx_back_model, nx_front, atol=0.1)


def test_pitch_and_roll(meshes):
    v, f = meshes("spot")
    top = render_mesh(v, f, size=128, pitch=90)
    also_top = render_mesh(v, f, size=128, up="-z")
    assert (top.mask == also_top.mask).mean() > 0.999
    base = render_mesh(v, f, size=128, margin=0.0)
    rolled = render_mesh(v, f, size=base.mask.shape[0], roll=90, margin=0.0)
    # Roll 90 turns the picture a quarter counter-clockwise.
    rotated = np.rot90(base.mask)
    assert abs(rolled.mask.shape[0] - rotated.shape[0]) <= 1
    h = min(rolled.mask.shape[0], rotated.shape[0])
    inter = (rolled.mask[:h] & rotated[:h]).sum()
    union = (rolled.mask[:h] | rotated[:h]).sum()
    assert inter / union > 0.97


# ---------------------------------------------------------------------------------------------
# The node and its files


def test_node_reads_every_format(meshes, tmp_path):
    v, f = meshes("spot")
    ref = render_mesh(v, f, size=96)
    tm = trimesh.Trimesh(v, f, process=False)
    for ext in ("obj", "stl", "ply", "off", "glb"):
        path = tmp_path / f"spot.{ext}"
        tm.export(path)
        out = render_mesh_node.spec.call(path=str(path), size=96, up="y", yaw=0.0, pitch=0.0, roll=0.0,
                               margin=0.05, smooth=True, crease=45.0)
        assert set(out) == {"normals", "height", "mask"}
        if ext == "glb":  # glTF is Y-up like the OBJ; the reader keeps the axes
            assert out["mask"].shape == ref.mask.shape
        assert (out["mask"] == ref.mask).mean() > 0.999, ext
        assert np.abs(out["normals"] - ref.normals).max() < 1e-3, ext


def test_bad_files_are_user_errors(tmp_path):
    kw = dict(size=64, up="y", yaw=0.0, pitch=0.0, roll=0.0, margin=0.05, smooth=True, crease=45.0)
    with pytest.raises(InputFileError, match="not found"):
        render_mesh_node.spec.call(path=str(tmp_path / "missing.obj"), **kw)
    bad = tmp_path / "junk.stl"
    bad.write_bytes(b"\x00\x01garbage" * 3)
    with pytest.raises(InputFileError, match="junk.stl"):
        render_mesh_node.spec.call(path=str(bad), **kw)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\nv 0 0 0\n")
    with pytest.raises(InputFileError, match="empty.obj"):
        render_mesh_node.spec.call(path=str(empty), **kw)
    other = tmp_path / "model.xyz"
    other.write_text("1 2 3\n")
    with pytest.raises(InputFileError, match="unsupported"):
        render_mesh_node.spec.call(path=str(other), **kw)


def test_edge_on_model_is_refused():
    v = np.array([[0, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    with pytest.raises(InputDataError):
        render_mesh(v, np.array([[0, 1, 2]]), size=32)


def test_picture_size_limit_is_a_user_error(meshes):
    v, f = meshes("teapot")
    with pytest.raises(InputDataError, match="limit"):
        render_mesh(v, f, size=1000, max_pixels=100_000)
    assert render_mesh(v, f, size=3).mask.shape[1] == 3


def test_faces_naming_missing_vertices_are_refused():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    for bad in ([[0, 1, 3]], [[0, -1, 2]]):
        with pytest.raises(InputDataError, match="the mesh's faces index missing vertices"):
            render_mesh(v, np.array(bad), size=16)


def test_orient_faces_pairs_edges_exactly_with_indices_past_float_precision():
    """The edges shared by two faces are told apart exactly however many vertices the mesh
    has: here indices near 2**29 of 2**30, where a float key of the pair would merge edges
    one index apart."""
    from nodes.render_mesh import orient_faces

    n = 1 << 30
    a, b = (1 << 29) + 10, (1 << 29) + 20
    x, y, z = a + 30, a + 40, a + 50
    # T1 and T2 share a -> b running the same way (one must turn); T3's edge (a + 1, b) is
    # another edge, next to it
    faces = np.array([[a, b, x], [a, b, y], [a + 1, b, z]], np.int64)
    out = orient_faces(faces, n)
    edges = lambda f: {(int(f[i]), int(f[(i + 1) % 3])) for i in range(3)}  # noqa: E731
    assert (b, a) in edges(out[1]) and (a, b) in edges(out[0])  # wound as one patch
    assert np.array_equal(out[0], faces[0]) and np.array_equal(out[2], faces[2])


def test_render_mesh_defaults_are_the_nodes_declared_defaults():
    """Calling render_mesh with only the model renders what a recipe leaving every view param
    out renders."""
    import inspect

    from nodes.render_mesh import VIEW_PARAMS

    sig = inspect.signature(render_mesh).parameters
    assert {p.name: sig[p.name].default for p in VIEW_PARAMS} == {
        p.name: p.default for p in VIEW_PARAMS}
