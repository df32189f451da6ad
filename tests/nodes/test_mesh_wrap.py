"""The wrap node: reliefs on cylinders, sphere caps and objects, closed and measured along the
surface normal."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graph.context import null_context
from nodes.mesh import check_solid
from nodes.mesh.node import wrap_node
from nodes.mesh.wrap import relief_depths, wrap_cylinder, wrap_mesh, wrap_sphere, load_target
from tests.helpers import run_cli, write_recipe
from tests.nodes._plan import assert_refused

H, W, DEPTH = 24, 48, 3.0


def _relief():
    yy, xx = np.mgrid[0:H, 0:W]
    r2 = (yy - 12.0) ** 2 / 9.0 ** 2 + (xx - 24.0) ** 2 / 18.0 ** 2
    mask = r2 < 1
    z = np.where(mask, 10 * np.sqrt(np.clip(1 - r2, 0, 1)) + np.cos(xx / 2.0), 0.0)
    return z.astype(np.float32), mask


def _solid(mesh):
    t = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)
    assert t.is_watertight and t.is_winding_consistent
    assert t.volume > 0
    check_solid(mesh)
    return t


def _at_pixels(u, v, z_mm):
    """Expected Z at parameter positions (u, v in pixels from the picture's top-left corner)
    that are pixel centres; a mask of those positions."""
    cu, cv = u - 0.5, v - 0.5
    on = (np.abs(cu - np.rint(cu)) < 1e-6) & (np.abs(cv - np.rint(cv)) < 1e-6)
    j, i = np.rint(cu).astype(int), np.rint(cv).astype(int)
    on &= (j >= 0) & (j < W) & (i >= 0) & (i < H)
    want = np.zeros(len(u))
    want[on] = z_mm[i[on], j[on]]
    return want, on


@pytest.mark.parametrize("angle, wall", [(360, 2.0), (360, 0.0), (150, 2.0), (270, 0.0)])
def test_cylinder_is_closed_and_heights_are_radial(angle, wall):
    z, mask = _relief()
    z_mm = relief_depths(z, mask, DEPTH)
    R = 20.0
    m = wrap_cylinder(z_mm, R, angle, wall)
    t = _solid(m)
    s = R * np.radians(angle) / W
    v = np.asarray(m.vertices)
    r = np.hypot(v[:, 0], v[:, 1])
    outer = r > R - 1e-9
    phi = np.mod(np.arctan2(v[:, 1], v[:, 0]), 2 * np.pi)
    want, on = _at_pixels(phi * R / s, H - v[:, 2] / s, z_mm)
    on &= outer
    assert on.sum() == H * W  # every sample is a vertex on the outer surface
    assert np.abs((r - R)[on] - want[on]).max() <= 0.01 * DEPTH
    assert t.bounds[1][2] == pytest.approx(H * s)  # the picture's height along the axis
    assert r.max() <= R + DEPTH + 1e-9
    if wall:
        assert r.min() == pytest.approx(R - wall)
    else:
        assert r.min() == pytest.approx(0.0, abs=1e-9)  # filled to the axis


@pytest.mark.parametrize("angle, wall", [(90, 2.0), (100, 0.0), (240, 3.0), (300, 0.0)])
def test_sphere_cap_is_closed_and_heights_are_radial(angle, wall):
    z, mask = _relief()
    z_mm = relief_depths(z, mask, DEPTH)
    R = 30.0
    m = wrap_sphere(z_mm, R, angle, wall)
    _solid(m)
    s = R * np.radians(angle) / min(H, W)
    v = np.asarray(m.vertices)
    r = np.linalg.norm(v, axis=1)
    theta = np.arccos(np.clip(v[:, 2] / np.maximum(r, 1e-12), -1, 1))
    phi = np.arctan2(v[:, 1], v[:, 0])
    d = theta * R / s  # pixels from the picture's centre
    want, on = _at_pixels(W / 2 + d * np.cos(phi), H / 2 - d * np.sin(phi), z_mm)
    on &= r > R - 1e-9
    # the samples inside the inscribed circle (diameter min(H, W) = 24 px)
    yy, xx = np.mgrid[0:H, 0:W]
    inside = np.hypot(xx + 0.5 - W / 2, yy + 0.5 - H / 2) <= min(H, W) / 2
    assert on.sum() == inside.sum()
    assert np.abs((r - R)[on] - want[on]).max() <= 0.01 * DEPTH
    assert theta[r > R - 1e-9].max() <= np.radians(angle) / 2 + 1e-6


@pytest.fixture(scope="module")
def box_stl(tmp_path_factory):
    import manifold3d

    m = manifold3d.Manifold.cube([60.0, 40.0, 10.0], center=True).to_mesh()
    tm = trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts))
    path = tmp_path_factory.mktemp("target") / "box.stl"
    tm.export(path)
    return path


def test_relief_on_an_object_is_one_solid_larger_than_it(box_stl):
    z, mask = _relief()
    z_mm = relief_depths(z, mask, DEPTH)
    target = load_target(box_stl)
    m = wrap_mesh(z_mm, mask, target, [0, 0, -1], None, 36.0, 1.0)  # 0.75 mm per pixel
    t = _solid(m)
    assert len(t.split(only_watertight=False)) == 1
    assert t.volume > target.volume + 1.0
    assert t.bounds[1][2] == pytest.approx(5.0 + DEPTH, abs=1e-6)  # lid top at z = 5
    # heights above the lid (its normal is +z) at the pixel centres equal Z
    v = np.asarray(m.vertices)
    s = 36.0 / W
    up = v[:, 2] > 5.0 + 1e-9
    want, on = _at_pixels(v[:, 0] / s + W / 2, H / 2 - v[:, 1] / s, z_mm)
    on &= up
    assert on.sum() > 0.5 * (z_mm > 0).sum()
    assert np.abs((v[:, 2] - 5.0)[on] - want[on]).max() <= 0.01 * DEPTH


def test_relief_reaching_the_picture_edge_and_simplified_stays_one_solid(box_stl):
    z, _ = _relief()
    z_mm = relief_depths(z + 1.0, None, DEPTH)  # no mask: the whole picture, up to its edges
    target = load_target(box_stl)
    full = wrap_mesh(z_mm, np.ones(z.shape, bool), target, [0, 0, -1], None, 36.0, 1.0)
    t_full = _solid(full)
    simple = wrap_mesh(z_mm, np.ones(z.shape, bool), target, [0, 0, -1], None, 36.0, 1.0,
                       simplify_mm=0.05)
    t = _solid(simple)
    assert len(simple.faces) < len(full.faces)
    assert t.volume == pytest.approx(t_full.volume, rel=0.01)
    # every sample stays within simplify_mm along the projection (-z): the top's height there
    from nodes.mesh import top_surface

    s = 36.0 / W
    shift = np.array([18.0, 9.0, 0.0])  # the picture's lower-left corner -> the origin
    a = top_surface(type(full)(full.vertices + shift, full.faces), (H, W), 36.0)
    b = top_surface(type(simple)(simple.vertices + shift, simple.faces), (H, W), 36.0)
    assert s == pytest.approx(0.75)
    assert np.nanmax(np.abs(a - b)) <= 0.05 + 1e-9


def test_relief_on_a_curved_object_follows_its_normal(tmp_path):
    import manifold3d

    R = 25.0
    rod = manifold3d.Manifold.cylinder(60.0, R, -1.0, 256).to_mesh()
    tm = trimesh.Trimesh(np.asarray(rod.vert_properties)[:, :3], np.asarray(rod.tri_verts))
    tm.export(tmp_path / "rod.stl")
    z, mask = _relief()
    z_mm = relief_depths(z, mask, DEPTH)
    m = wrap_mesh(z_mm, mask, load_target(tmp_path / "rod.stl"), [0, -1, 0], [0, 0, 30.0],
                  24.0, 1.0)
    t = _solid(m)
    assert t.volume > tm.volume
    v = np.asarray(m.vertices)
    r = np.hypot(v[:, 0], v[:, 1])
    # the highest point stands DEPTH above the (faceted, 256-gon) surface along its normal
    assert r.max() == pytest.approx(R + DEPTH, abs=0.01 * DEPTH + R * (1 - np.cos(np.pi / 256)))


def test_node_runs_each_surface(box_stl):
    z, mask = _relief()
    ctx = null_context()
    for kw in (dict(surface="cylinder", radius_mm=20.0, angle_deg=360.0, wall_mm=2.0),
               dict(surface="sphere", radius_mm=20.0, angle_deg=120.0, wall_mm=0.0),
               dict(surface="mesh", radius_mm=20.0, angle_deg=360.0, wall_mm=1.0)):
        m = wrap_node(z, mask, depth_mm=DEPTH, target=box_stl, direction=[0, 0, -1],
                      center=None, width_mm=30.0, simplify_mm=0.0, ctx=ctx, **kw)
        _solid(m)


NODE = "  z: {{type: h_function, params: {{width: 8, height_px: 8}}}}\n" \
       "  w: {{type: wrap, in: {{height: z}}, params: {{{p}}}}}\n"


@pytest.mark.parametrize("params, fragments", [
    ("angle_deg: 400", ["angle_deg"]),
    ("angle_deg: 0", ["angle_deg"]),
    ("surface: sphere, angle_deg: 360", ["angle_deg", "sphere"]),
    ("wall_mm: 50, radius_mm: 40", ["wall_mm", "radius_mm"]),
    ("surface: mesh", ["target"]),
    ("depth_mm: 1e9", ["depth_mm"]),
    ("angle_deg: 1e-6", ["angle_deg", "arc"]),
    ("surface: sphere, angle_deg: 0.0001, radius_mm: 40", ["angle_deg", "arc"]),
])
def test_bad_combinations_are_refused_when_planning(tmp_path, params, fragments):
    assert_refused(tmp_path, NODE.format(p=params), "node 'w'", *fragments)


def test_validate_refuses_a_target_that_is_not_watertight(tmp_path, capsys, box_stl):
    tm = trimesh.load(box_stl)
    open_box = trimesh.Trimesh(tm.vertices, tm.faces[:-1])  # one triangle missing
    open_box.export(tmp_path / "open.stl")
    recipe = write_recipe(tmp_path, "version: 1\nnodes:\n" + NODE.format(
        p="surface: mesh, target: open.stl"))
    code, _, err = run_cli(["validate", recipe], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
    assert "target" in lines[0] and "watertight" in lines[0]
    # the closed box passes
    (tmp_path / "box.stl").write_bytes(box_stl.read_bytes())
    recipe.write_text("version: 1\nnodes:\n" + NODE.format(p="surface: mesh, target: box.stl"))
    code, _, err = run_cli(["validate", recipe], capsys)
    assert code == 0, err


def test_every_numeric_param_is_bounded():
    for p in wrap_node.spec.params:
        if p.kind == "float":
            assert (p.ge is not None or p.gt is not None) and p.le is not None, p.name
        if p.kind == "list":
            assert p.ge is not None and p.le is not None and p.length, p.name


def test_wrapped_solids_read_back_from_stl(tmp_path, box_stl):
    from nodes.mesh_io import stl_bytes

    z, mask = _relief()
    z_mm = relief_depths(z, mask, DEPTH)
    for name, m in (("tube", wrap_cylinder(z_mm, 20.0, 360.0, 2.0)),
                    ("cap", wrap_sphere(z_mm, 30.0, 120.0, 2.0)),
                    ("lid", wrap_mesh(z_mm, mask, load_target(box_stl), [0, 0, -1], None, 36.0,
                                      1.0))):
        path = tmp_path / f"{name}.stl"
        path.write_bytes(stl_bytes(m))
        t = trimesh.load(path, force="mesh")  # welded on reading
        assert t.is_watertight and t.is_winding_consistent, name
        assert t.volume == pytest.approx(_solid(m).volume, rel=1e-4), name


def test_a_picture_off_the_object_or_too_small_is_refused(box_stl):
    from graph.errors import InputDataError

    target = load_target(box_stl)
    z, mask = _relief()
    z_mm = relief_depths(z, mask, DEPTH)
    with pytest.raises(InputDataError, match="does not meet the target") as exc:
        wrap_mesh(z_mm, mask, target, [0, 0, -1], [500.0, 0.0, 0.0], 36.0, 1.0)
    assert exc.value.field == "direction"
    tiny = np.ones((2, 5))
    with pytest.raises(InputDataError, match="too small") as exc:
        wrap_mesh(tiny, tiny > 0, target, [0, 0, -1], None, 20.0, 1.0)
    assert exc.value.field == "height"
    # a foreground on the outermost samples only (never placed) is named as such, not as a
    # picture that misses the object
    ring = np.zeros((40, 40), bool)
    ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
    with pytest.raises(InputDataError, match="outermost samples") as exc:
        wrap_mesh(np.where(ring, 1.0, 0.0), ring, target, [0, 0, -1], None, 20.0, 1.0)
    assert exc.value.field == "mask"


@pytest.mark.parametrize("size", [4e31, 1e12, 1e20, 4e-29, 0.05])
def test_a_target_of_an_unprintable_size_is_refused_for_its_size(tmp_path, capsys, size):
    """Coordinates are read as they are (no scaling for display), and a target outside
    0.1 .. 100000 mm is refused as such, not as 'not watertight'."""
    trimesh.creation.box(extents=[size] * 3).export(tmp_path / "box.stl")
    recipe = write_recipe(tmp_path, "version: 1\nnodes:\n" + NODE.format(
        p="surface: mesh, target: box.stl"))
    code, _, err = run_cli(["validate", recipe], capsys)
    assert code == 2 and "mm across" in err and "watertight" not in err, err
    assert f"{size:.3g}" in err


def test_a_broken_solid_fails_the_node_naming_its_params(tmp_path, capsys, monkeypatch):
    import nodes.mesh.wrap as wrap
    from graph.types import Mesh

    real = wrap.wrap_cylinder

    def open_tube(*args):
        m = real(*args)
        return Mesh(m.vertices, m.faces[:-2])  # two triangles short of closed

    monkeypatch.setattr(wrap, "wrap_cylinder", open_tube)
    recipe = write_recipe(tmp_path, "version: 1\nnodes:\n" + NODE.format(p="angle_deg: 90")
                          + "outputs: {w.stl: w}\n")
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / "o", "--no-cache"], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "node 'w'" in err, err
    assert "watertight" in err and "angle_deg 90" in err and "radius_mm 40" in err
    assert not (tmp_path / "o").exists()


def test_shell_points_lie_along_the_surface_normal_and_the_depth_maps_follow_them():
    """Per sample of the projected relief: the outer point is the surface point moved along
    its normal by the relief's height, the inner one moved by -wall; a cut point moves its
    inside end's surface point within that end's tangent plane. The depth maps the adaptive
    sides are fitted to are those points' depths along the projection, 0 outside."""
    from nodes.mesh.grid import cut_grid
    from nodes.mesh.wrap import _along_normal, _sheet_points

    rng = np.random.default_rng(8)
    h, w = 12, 15
    yy, xx = np.mgrid[0:h, 0:w]
    inside = ((yy - 6.0) ** 2 / 16 + (xx - 7.0) ** 2 / 30 < 1) & (rng.random((h, w)) < 0.9)
    xs, ys = np.arange(w) * 0.7 - 4.0, 3.0 - np.arange(h) * 0.7
    surf = rng.uniform(-2, 2, (h, w))
    nrm = rng.uniform(-0.6, 0.6, (h, w, 3)) + [0, 0, 1]
    nrm /= np.linalg.norm(nrm, axis=2, keepdims=True)
    assert nrm[..., 2].min() > 0.3
    z_mm = rng.uniform(0, 3, (h, w))
    wall = 1.3
    R = np.ascontiguousarray(np.linalg.qr(rng.normal(size=(3, 3)))[0])
    c = np.array([5.0, -2.0, 7.0])
    g = cut_grid(z_mm, inside, xs, ys)
    outer, inner, outer_w = (np.full((g.n_top, 3), np.nan) for _ in range(3))
    _sheet_points(inside, g.hcut, g.vcut, xs, ys, surf, nrm, g.top, wall, R, c, outer, inner,
                  outer_w)
    r, q = np.nonzero(inside)
    P = np.stack([xs[q], ys[r], surf[r, q]], 1)
    n = nrm[r, q]
    k = len(r)
    np.testing.assert_allclose(outer[:k], P + n * z_mm[r, q, None], atol=1e-12)
    np.testing.assert_allclose(inner[:k], P - n * wall, atol=1e-12)
    # the cut points: horizontal then vertical, each from its inside end
    ends = []
    for cut, (dr, dq) in ((g.hcut, (0, 1)), (g.vcut, (1, 0))):
        cr, cq = np.nonzero(cut)
        keep = inside[cr, cq]
        ends.append((np.where(keep, cr, cr + dr), np.where(keep, cq, cq + dq)))
    er, eq = np.concatenate([e[0] for e in ends]), np.concatenate([e[1] for e in ends])
    assert len(er) == g.n_top - k > 10
    E, nE = np.stack([xs[eq], ys[er], surf[er, eq]], 1), nrm[er, eq]
    base_o = outer[k:] - nE * z_mm[er, eq, None]
    base_i = inner[k:] + nE * wall
    np.testing.assert_allclose(base_o, base_i, atol=1e-12)
    np.testing.assert_allclose(base_o[:, :2], g.top[k:, :2], atol=1e-12)  # at the cut
    np.testing.assert_allclose(np.sum((base_o - E) * nE, 1), 0, atol=1e-12)  # tangent plane
    np.testing.assert_allclose(outer_w, outer @ R + c, atol=1e-12)
    # the depth maps (over memory that held other numbers)
    for _ in range(3):
        junk = np.full((h, w), 7.0)
        del junk
        inward = _along_normal(inside, surf, nrm, inward=wall)
        junk = np.full((h, w), 7.0)
        del junk
        outward = _along_normal(inside, surf, nrm, outward=z_mm)
        assert np.all(inward[~inside] == 0) and np.all(outward[~inside] == 0)
        np.testing.assert_allclose(inward[inside], inner[:k, 2], atol=1e-12)
        np.testing.assert_allclose(outward[inside], outer[:k, 2], atol=1e-12)


@pytest.mark.parametrize("params", [
    "angle_deg: 0.5, radius_mm: 1000",  # any angle above 0 whose arc is wide enough
    "surface: sphere, angle_deg: 359.9",
    "wall_mm: 39.9, radius_mm: 40",
    "wall_mm: 0",
    "surface: mesh, target: nowhere.stl, wall_mm: 0.5, simplify_mm: 0.5",
    "surface: mesh, target: nowhere.stl, wall_mm: 0.5, direction: [0, 0, 0.001]",
])
def test_what_the_bounds_allow_is_planned(tmp_path, params):
    from tests.nodes._plan import plan_error

    assert plan_error(tmp_path, NODE.format(p=params)) is None


@pytest.mark.parametrize("d", [[0, 0, -1], [0.3, -1, 0.2], [0, 1, 0], [1, 0.5, 0.1],
                               [0, -0.95, 0.3], [0, 0.85, 0.5]])
def test_projection_frame_is_right_handed_with_the_documented_up(d):
    """u, v, w: w = -direction; v the world's +y made square to it, or +z when the direction
    is near the y axis (|d_y| >= 0.9 once unit); u = v x w."""
    from graph.errors import InputDataError
    from nodes.mesh.wrap import _frame

    u, v, w = _frame(np.array(d, float) * 3.0)
    unit = np.asarray(d, float) / np.linalg.norm(d)
    np.testing.assert_allclose(w, -unit, atol=1e-12)
    F = np.stack([u, v, w])
    np.testing.assert_allclose(F @ F.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.cross(u, v), w, atol=1e-12)
    up = np.array([0.0, 0.0, 1.0]) if abs(unit[1]) >= 0.9 else np.array([0.0, 1.0, 0.0])
    want = up - (up @ unit) * unit
    np.testing.assert_allclose(v, want / np.linalg.norm(want), atol=1e-12)
    with pytest.raises(InputDataError, match="zero vector"):
        _frame([0.0, 0.0, 0.0])


def test_relief_depths_map_the_foreground_and_refuse_bad_maps():
    """0 at min(0, min z), depth_mm at max z, the background at 0 (docs: the relief's heights
    Z as map_heights with base 0)."""
    from graph.errors import InputDataError

    z = np.array([[1.0, 3.0, -1.0], [5.0, 2.0, 0.0]])
    mask = np.array([[True, True, False], [True, False, True]])
    got = relief_depths(z, mask, 4.0)
    zm = np.where(mask, z, 0.0)
    lo = min(0.0, zm.min())
    np.testing.assert_allclose(got, 4.0 * (zm - lo) / (zm.max() - lo))
    assert got[0, 2] == 0 and got[1, 0] == 4.0
    np.testing.assert_allclose(relief_depths(z, None, 2.0), 2.0 * (z + 1.0) / 6.0)
    bad = z.copy()
    bad[1, 1] = np.nan
    assert relief_depths(bad, mask, 1.0)[1, 1] == 0  # not used: no matter
    for args, says, field in [
        ((bad, None), "height holds 1 non-finite value(s) (first at row 1, column 1)", "height"),
        ((z, np.ones((3, 2), bool)), "mask is 2x3 but height is 3x2", "mask"),
        ((np.zeros(5), None), "height must be a non-empty H x W map, got shape (5,)", "height"),
        ((np.zeros((0, 4)), None), "non-empty", "height"),
    ]:
        with pytest.raises(InputDataError) as e:
            relief_depths(*args, 1.0)
        assert says in str(e.value) and e.value.field == field


def test_an_inside_out_target_is_turned_outward_and_a_missing_one_names_target(tmp_path):
    from graph.errors import InputFileError

    box = trimesh.creation.box(extents=[20.0, 10.0, 8.0])
    trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False).export(tmp_path / "in.stl")
    t = load_target(tmp_path / "in.stl")
    assert t.volume == pytest.approx(1600.0) and t.is_winding_consistent
    with pytest.raises(InputFileError) as e:
        load_target(tmp_path / "none.stl")
    assert e.value.field == "target" and "not found" in str(e.value)
