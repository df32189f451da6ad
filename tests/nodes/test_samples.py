"""The embedded sample scenes: watertight solids, rendered like render_mesh, analytic checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from nodes.mesh_io import load_mesh
from nodes.render_mesh import render_mesh
from nodes.samples import SAMPLES, build_manifold, build_sample, sample_node, write_samples

VIEW = dict(up="y", yaw=0.0, pitch=0.0, roll=0.0, margin=0.05, smooth=True, crease=45.0)


def pixel_xy(r):
    """Model x, y of every pixel centre (default view: view = model coordinates)."""
    rows, cols = r.mask.shape
    x = r.view.x0 + (np.arange(cols) + 0.5) / r.view.scale
    y = r.view.y_top - (np.arange(rows) + 0.5) / r.view.scale
    return np.meshgrid(x, y)


def _torus_shape(mesh):
    r = render_mesh(mesh.vertices, mesh.faces, size=192)
    big, small = 30.0, 12.0
    x, y = pixel_xy(r)
    rho = np.hypot(x, y)
    inside = np.abs(rho - big) < small
    edge = np.abs(np.abs(rho - big) - small) < 1.5 / r.view.scale  # within 1.5 px of the outline
    assert (r.mask == inside)[~edge].all()
    m = r.mask & ~edge
    z = np.sqrt(np.maximum(small ** 2 - (rho - big) ** 2, 0))
    # Height: the analytic top surface in pixel units, up to the offset putting its minimum at 0.
    diff = r.height[m] - z[m] * r.view.scale
    assert np.abs(diff - np.median(diff)).max() < 0.15
    radial = np.stack([x, y], axis=-1) / np.maximum(rho, 1e-9)[..., None]
    n = np.concatenate([radial * ((rho - big) / small)[..., None], (z / small)[..., None]], -1)
    cos = np.sum(n[m] * r.normals[m], axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.5


def _golf_shape(mesh):
    r = render_mesh(mesh.vertices, mesh.faces, size=256)
    radius = 21.335
    x, y = pixel_xy(r)
    area = r.mask.sum() / r.view.scale ** 2
    assert math.pi * (radius - 0.5) ** 2 < area < math.pi * radius ** 2
    # The dimples push the surface in: below the ideal sphere by up to a few tenths of a mm.
    m = r.mask & (np.hypot(x, y) < 0.7 * radius)
    z_sphere = np.sqrt(radius ** 2 - x[m] ** 2 - y[m] ** 2)
    z = r.height[m] / r.view.scale + r.view.z0
    dent = z_sphere - z
    assert dent.min() > -0.02 and 0.15 < dent.max() < 0.6
    assert np.mean(dent > 0.05) > 0.3  # dimples cover much of the ball
    # ... and tilt the normals away from the sphere's.
    n_sphere = np.stack([x[m], y[m], z_sphere], axis=1) / radius
    tilt = np.degrees(np.arccos(np.clip(np.sum(n_sphere * r.normals[m], axis=1), -1, 1)))
    assert np.percentile(tilt, 90) > 5
    # Every vertex: on the sphere, or on the cap of its nearest dimple (footprint radius a =
    # 0.47 of the closest centres' distance, depth 0.16 a), which meets the sphere at its rim.
    from scipy.spatial import cKDTree

    from nodes.samples import _fibonacci_sphere

    centres = _fibonacci_sphere(336)
    v = mesh.vertices
    rv = np.linalg.norm(v, axis=1)
    dist, _ = cKDTree(centres).query(v / rv[:, None])
    t = 2 * radius * np.arcsin(dist / 2)  # arc length to the nearest centre
    spacing = radius * cKDTree(centres).query(centres, k=2)[0][:, 1].min()  # straight, in mm
    a = 0.47 * spacing
    depth = 0.16 * a
    rho = (a * a + depth * depth) / (2 * depth)  # the cap's sphere: through the rim and bottom
    cap = np.where(t < a, np.sqrt(np.maximum(rho * rho - t * t, 0)) - (rho - depth), 0.0)
    assert np.abs((radius - rv) - cap).max() < 1e-6 * radius
    assert (t < a).mean() > 0.5 and cap.max() == pytest.approx(depth, rel=0.05)


def _star_dome_shape(mesh):
    r = render_mesh(mesh.vertices, mesh.faces, size=192)
    x, y = pixel_xy(r)
    rho = np.hypot(x, y)
    assert (r.mask == (rho < 40.0))[np.abs(rho - 40.0) > 1.5 / r.view.scale].all()
    i, j = np.unravel_index(np.argmax(r.height), r.height.shape)
    assert math.hypot(x[i, j], y[i, j]) < 1.0  # the apex of the star is the highest point
    dome = np.stack([x, y, np.sqrt(np.maximum(40.0 ** 2 - rho ** 2, 0))], -1) / 40.0
    off = np.degrees(np.arccos(np.clip(np.sum(dome * r.normals, -1), -1, 1)))[r.mask]
    assert 0.05 < np.mean(off > 5) < 0.4  # the star's facets, and nothing else


def _scene_shape(mesh):
    """The demo's scene seen from above, in mm: a 110 x 80 plate 4 thick with corners of
    radius 8, a ball (radius 14, centre 11 above the bottom), a ring (radii 12 and 4.5, its
    axis at height 6), a cone (radius 11, apex 21 high) and six half-sunk beads (radius 4) on a
    circle of radius 10; every top surface where its formula puts it."""
    r = render_mesh(mesh.vertices, mesh.faces, size=192)
    x, y = pixel_xy(r)
    z = r.height / r.view.scale + r.view.z0
    edge = 1.5 / r.view.scale  # within 1.5 px of an outline: left out
    # the outline: a rounded rectangle
    qx, qy = np.maximum(np.abs(x) - (55 - 8), 0), np.maximum(np.abs(y) - (40 - 8), 0)
    outside = np.hypot(qx, qy) - 8
    assert (r.mask == (outside < 0))[np.abs(outside) > edge].all()
    near = np.zeros(r.mask.shape, bool)
    ball = np.hypot(x + 30, y - 12)
    m = ball < 13
    assert np.abs(z[m] - (11 + np.sqrt(14 ** 2 - ball[m] ** 2))).max() < 0.05
    near |= ball < 14 + edge
    rho = np.hypot(x - 22, y - 16)
    m = np.abs(rho - 12) < 4
    assert np.abs(z[m] - (6 + np.sqrt(4.5 ** 2 - (rho[m] - 12) ** 2))).max() < 0.05
    near |= np.abs(rho - 12) < 4.5 + edge
    cone = np.hypot(x - 8, y + 18)
    m = cone < 10
    assert np.abs(z[m] - (3 + 18 * (1 - cone[m] / 11))).max() < 0.05
    near |= cone < 11 + edge
    for k in range(6):
        bead = np.hypot(x - 38 - 10 * math.cos(k * math.pi / 3),
                        y + 20 - 10 * math.sin(k * math.pi / 3))
        m = bead < 3.5
        assert m.sum() > 20 and np.abs(z[m] - (4 + np.sqrt(16 - bead[m] ** 2))).max() < 0.05, k
        near |= bead < 4 + edge
    # the cube: centred at (-28, -18, 8), every corner 9 sqrt(3) from its centre
    cube = (np.abs(x + 28) < 3) & (np.abs(y + 18) < 3)
    assert (z[cube] > 8).all() and z[cube].max() < 8 + 9 * math.sqrt(3)
    near |= np.hypot(x + 28, y + 18) < 9 * math.sqrt(3) + edge
    plate = r.mask & ~near & (outside < -edge)
    assert plate.mean() > 0.4 and np.abs(z[plate] - 4).max() < 1e-6


def test_write_samples_round_trip(tmp_path):
    paths = write_samples(tmp_path / "a", names=("torus", "scene"))
    again = write_samples(tmp_path / "b", names=("torus", "scene"))
    assert [p.name for p in paths] == ["torus.obj", "scene.obj"]
    for p, q in zip(paths, again):
        assert p.read_bytes() == q.read_bytes()  # deterministic files
        v, f = load_mesh(p)
        out = sample_node.spec.call(name=p.stem, size=128, **VIEW)
        r = render_mesh(v, f, size=128)
        assert (r.mask == out["mask"]).mean() > 0.999
        assert np.abs(r.normals - out["normals"]).max() < 1e-3


def test_sample_renders_a_mesh_file_given_as_path(tmp_path):
    """`path` swaps the built-in scene for a mesh file: the written sample renders the same."""
    from nodes.samples import write_samples

    (obj,) = write_samples(tmp_path, names=("torus",))
    built = sample_node.spec.call(name="golf", size=96, **VIEW, path=None)
    fromfile = sample_node.spec.call(name="golf", size=96, **VIEW, path=str(obj))
    torus = sample_node.spec.call(name="torus", size=96, **VIEW)
    assert (fromfile["mask"] == torus["mask"]).all()
    assert not (fromfile["mask"] == built["mask"]).all()


def test_up_auto_is_y_for_the_built_in_scenes_and_the_files_rule_for_a_file(tmp_path):
    """The built-in scenes face the viewer (the star on its dome has a flat base at -z, which
    would make find_up stand it up); a file with up: auto is turned as find_up says (a tall
    pyramid on its base: up is z)."""
    from graph.types import Mesh
    from nodes.render_mesh import find_up
    from nodes.samples import write_obj

    view = {**VIEW, "size": 48}
    auto = {**view, "up": "auto"}
    built = sample_node.spec.call(name="star_dome", **auto)
    assert (built["normals"] == sample_node.spec.call(name="star_dome", **view)["normals"]).all()
    v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [5, 5, 40]], np.float64)
    f = np.array([[0, 2, 1], [0, 3, 2], [0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    write_obj(tmp_path / "pyramid.obj", Mesh(v, f))
    v, f = load_mesh(tmp_path / "pyramid.obj")
    assert find_up(v, f, tmp_path / "pyramid.obj") == "z"
    fromfile = sample_node.spec.call(name="golf", path=str(tmp_path / "pyramid.obj"), **auto)
    upright = sample_node.spec.call(name="golf", path=str(tmp_path / "pyramid.obj"),
                                    **{**view, "up": "z"})
    assert (fromfile["mask"] == upright["mask"]).all()
    assert fromfile["mask"].shape[0] > fromfile["mask"].shape[1]  # standing: taller than wide


def test_the_dimples_sit_on_a_golden_angle_spiral():
    """n points at heights z_k = 1 - (2k + 1) / n, each turned by the golden angle
    pi (3 - sqrt 5) from the one before: unit vectors, about evenly spread."""
    from nodes.samples import _fibonacci_sphere

    p = _fibonacci_sphere(50)
    assert p.shape == (50, 3)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(p[:, 2], 1 - (2 * np.arange(50) + 1) / 50, atol=1e-12)
    turn = np.diff(np.unwrap(np.arctan2(p[:, 1], p[:, 0])))
    np.testing.assert_allclose(np.mod(turn, 2 * math.pi), math.pi * (3 - math.sqrt(5)) % (
        2 * math.pi), atol=1e-9)
    assert abs(p[:, 0].sum()) < 1.0 and abs(p[:, 1].sum()) < 1.0


def test_the_star_is_ten_points_alternately_27_and_11_from_the_centre():
    from nodes.samples import _star_polygon

    star = _star_polygon(27.0, 11.0)
    assert star.shape == (10, 2)
    np.testing.assert_allclose(np.hypot(star[:, 0], star[:, 1]), [27.0, 11.0] * 5)
    np.testing.assert_allclose(star[0], [0.0, 27.0], atol=1e-12)  # a tip straight up
    ang = np.degrees(np.arctan2(star[:, 1], star[:, 0]))
    np.testing.assert_allclose(np.mod(np.diff(ang), 360), 36.0)
    assert len(_star_polygon(2.0, 1.0, points=3)) == 6


SHAPES = {"torus": _torus_shape, "golf": _golf_shape, "star_dome": _star_dome_shape,
          "scene": _scene_shape}


@pytest.mark.parametrize("name", SAMPLES)
def test_samples_are_watertight_have_their_shapes_and_render(name):
    """Each sample is built afresh here (so that its builder runs in this test, whichever test
    made the process's kept copy), is the copy build_sample keeps, is watertight, has the
    shape its formulas give (the checks above) and renders."""
    import manifold3d

    solid = build_manifold(name)
    assert solid.status() == manifold3d.Error.NoError
    mesh = build_sample(name)
    assert build_sample(name) is mesh  # built once per process
    fresh = solid.to_mesh64()
    assert (np.asarray(fresh.vert_properties)[:, :3] == mesh.vertices).all()
    assert (np.asarray(fresh.tri_verts) == mesh.faces).all()
    assert not mesh.vertices.flags.writeable
    SHAPES[name](mesh)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
    out = sample_node.spec.call(name=name, size=128, **VIEW)
    assert set(out) == {"normals", "height", "mask"} and out["mask"].shape[1] == 128
    assert out["mask"].mean() > 0.3
    n = out["normals"][out["mask"]]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-5)
    assert (n[:, 2] >= 0).all() and not out["normals"][~out["mask"]].any()
