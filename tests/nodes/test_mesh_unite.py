"""A relief united with its object while the clear part of its sheet stays out of the boolean:
the same solid as uniting the whole shell, on convex and concave targets; and the clearance
grid and RTIN's nested bound it relies on."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nodes.mesh import check_solid, rtin_triangles, top_surface
from nodes.mesh import unite as unite_mod
from nodes.mesh.clearance import Grid
from nodes.mesh.wrap import relief_depths, wrap_mesh


def _tm(mesh):
    t = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)
    assert t.is_watertight and t.is_winding_consistent and t.volume > 0
    check_solid(mesh)
    return t


def _target(m):
    out = m.to_mesh()
    tm = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    assert tm.is_watertight
    return tm


def _vase():
    import manifold3d

    prof = [(0, 0), (22, 0), (27, 6), (31, 22), (32, 40), (29, 60), (20, 80), (15, 90),
            (17, 100), (0, 100)]
    return _target(manifold3d.CrossSection([prof]).revolve(96))


def _ridge_box():
    """A box whose top carries a tall ridge across the picture and a bowl dug into it: the
    relief lies beside a wall higher than itself and inside a concave hollow."""
    import manifold3d as m3

    box = m3.Manifold.cube([60.0, 40.0, 10.0], center=True)
    ridge = m3.Manifold.cube([2.0, 40.0, 8.0], center=True).translate([4.0, 0.0, 8.0])
    bowl = m3.Manifold.sphere(9.0, 64).translate([-12.0, 2.0, 9.0])
    return _target((box + ridge) - bowl)


def _relief(n, m=None):
    m = n if m is None else m
    yy, xx = np.mgrid[0:n, 0:m] / max(n, m)
    r2 = ((xx - 0.5 * m / max(n, m)) ** 2 + (yy - 0.5 * n / max(n, m)) ** 2) / 0.4 ** 2
    mask = r2 < 1
    z = 60 * np.sqrt(np.clip(1 - r2, 0, 1)) + 8 * np.sin(xx * 40) * np.cos(yy * 31)
    return np.where(mask, z, 0.0).astype(np.float32), mask


def _spy_unite(monkeypatch):
    """The list that each call of ``unite`` from wrap_mesh appends to: whether it left the
    clear part out."""
    seen = []
    real = unite_mod.unite

    def spy(*a, **k):
        out = real(*a, **k)
        seen.append(out[2])
        return out

    monkeypatch.setattr("nodes.mesh.wrap.unite", spy)
    return seen


def _both(monkeypatch, *args, **kw):
    """wrap_mesh with the clear part left out (checked it was) and with the whole shell
    united (the stand-in never built)."""
    seen = _spy_unite(monkeypatch)
    fast = wrap_mesh(*args, **kw)
    monkeypatch.setattr(unite_mod, "MIN_CLEAR", 2.0)  # never enough: the whole shell
    whole = wrap_mesh(*args, **kw)
    assert seen == [True, False]
    return fast, whole


def _same_solid(fast, whole, direction, shape, width, center, shells=1):
    """Equal volume and area, the same number of closed shells (voids count), and the same top
    seen along the projection (the relief's surface at full resolution wherever the whole
    union has it)."""
    a, b = _tm(fast), _tm(whole)
    assert a.volume == pytest.approx(b.volume, rel=1e-9)
    assert a.area == pytest.approx(b.area, rel=1e-9)
    assert len(a.split(only_watertight=False)) == len(b.split(only_watertight=False)) == shells
    # the tops along the projection, sampled on a grid finer than the picture's
    from nodes.mesh.wrap import _frame

    u, v, wv = _frame(direction)
    R = np.stack([u, v, wv])
    tops = []
    for m in (fast, whole):
        local = (np.asarray(m.vertices) - center) @ R.T + [0.5 * width, 0.5 * width, 0.0]
        tops.append(top_surface(type(m)(local, m.faces), shape, width))
    np.testing.assert_array_equal(np.isnan(tops[0]), np.isnan(tops[1]))
    ok = ~np.isnan(tops[0])
    assert ok.mean() > 0.3
    np.testing.assert_allclose(tops[0][ok], tops[1][ok], rtol=0, atol=1e-9)
    return a, b


@pytest.mark.parametrize("direction, shape", [([0, 1, 0], (96, 96)),
                                              ([0.3, 1, 0.2], (96, 130))])
def test_relief_on_a_vase_leaves_its_clear_part_out_and_gives_the_same_solid(monkeypatch,
                                                                             direction, shape):
    z, mask = _relief(*shape)
    z_mm = relief_depths(z, mask, 3.0)
    vase = _vase()
    center = np.array([0.0, 0.0, 45.0])
    fast, whole = _both(monkeypatch, z_mm, mask, vase, direction, center, 40.0, 1.5)
    a, _ = _same_solid(fast, whole, direction, (120, 120), 48.0, center)
    assert a.volume > vase.volume


def test_a_union_larger_than_its_reserved_room_is_appended_to_the_same_arrays(monkeypatch):
    """No room reserved after S: the union's part is appended instead of written in place,
    and the solid has the same bytes."""
    z, mask = _relief(96, 96)
    z_mm = relief_depths(z, mask, 3.0)
    vase = _vase()
    center = np.array([0.0, 0.0, 45.0])
    seen = _spy_unite(monkeypatch)
    placed = wrap_mesh(z_mm, mask, vase, [0, 1, 0], center, 40.0, 1.5)
    monkeypatch.setattr(unite_mod, "ROOM", 0)
    appended = wrap_mesh(z_mm, mask, vase, [0, 1, 0], center, 40.0, 1.5)
    assert seen == [True, True]  # both left the clear part out
    np.testing.assert_array_equal(np.asarray(appended.vertices), np.asarray(placed.vertices))
    np.testing.assert_array_equal(np.asarray(appended.faces), np.asarray(placed.faces))
    _tm(appended)


def test_relief_in_a_hollow_and_beside_a_higher_wall(monkeypatch):
    z, mask = _relief(80, 120)
    z_mm = relief_depths(z, mask, 2.0)
    target = _ridge_box()
    center = np.array([0.0, 0.0, 0.0])
    fast, whole = _both(monkeypatch, z_mm, mask, target, [0, 0, -1], center, 50.0, 1.0)
    a, _ = _same_solid(fast, whole, [0, 0, -1], (150, 150), 60.0, center)
    assert a.volume > target.volume + 1.0
    # the ridge stands out of the relief, whole: its top at z = 12 + the relief on it
    assert a.bounds[1][2] > 12.0


def test_a_pin_through_the_relief_leaves_a_hole_in_the_clear_part(monkeypatch):
    """A thin pin standing on the lid, taller than the relief, in the middle of it: the sheet
    around the pin is not clear (the pin stands above it), so the clear part has a hole, its
    stand-in a second wall loop around the pin; the pin comes out of the relief. (Where
    the relief's walls meet the pin's foot they close two small voids, in both unions.)"""
    import manifold3d as m3

    box = m3.Manifold.cube([60.0, 40.0, 10.0], center=True)
    pin = m3.Manifold.cylinder(9.0, 0.8, 0.8, 32).translate([1.0, -2.0, 4.0])
    target = _target(box + pin)
    z, mask = _relief(80, 120)
    z_mm = relief_depths(z, mask, 2.0)
    seen = []
    real = unite_mod._unite_without

    def spy(obj, tl, outer, inner, sheet, inner_faces, seg, clear, edges, *rest):
        from nodes.mesh.topology import order_loops

        seen.append(len(order_loops(edges[:, 0], edges[:, 1], len(outer))[1]) - 1)
        return real(obj, tl, outer, inner, sheet, inner_faces, seg, clear, edges, *rest)

    monkeypatch.setattr(unite_mod, "_unite_without", spy)
    fast, whole = _both(monkeypatch, z_mm, mask, target, [0, 0, -1], np.zeros(3), 50.0, 1.0)
    assert seen and seen[0] >= 2  # the clear part's outline and the hole around the pin
    a, _ = _same_solid(fast, whole, [0, 0, -1], (150, 150), 60.0, np.zeros(3), shells=3)
    assert a.bounds[1][2] > 13.0  # the pin's top (a piece of the relief on it), above the rest
    assert a.volume > target.volume + 1.0


def test_simplified_relief_on_a_vase(monkeypatch):
    z, mask = _relief(96)
    z_mm = relief_depths(z, mask, 3.0)
    center = np.array([0.0, 0.0, 45.0])
    fast, whole = _both(monkeypatch, z_mm, mask, _vase(), [0, 1, 0], center, 40.0, 1.5,
                        simplify_mm=0.02)
    _same_solid(fast, whole, [0, 1, 0], (120, 120), 48.0, center)


def test_clear_triangles_lie_above_every_target_triangle_they_cover():
    rng = np.random.default_rng(5)
    # a bumpy target sheet, and random small triangles around its height
    n = 24
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    tz = np.sin(xx * 0.5) * np.cos(yy * 0.4) * 2
    tv = np.stack([xx.ravel(), yy.ravel(), tz.ravel()], 1)
    ids = np.arange(n * n).reshape(n, n)
    a, b, c, d = ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:], ids[1:, :-1]
    tf = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                         np.stack([a, c, d], -1).reshape(-1, 3)])
    grid = Grid([0.0, 0.0], [n - 1.0, n - 1.0], 0.7)
    grid.envelope(tv, tf)
    centre = rng.uniform(1, n - 2, (4000, 2))
    offs = rng.normal(0, 0.6, (4000, 3, 2))
    sv = np.concatenate([(centre[:, None] + offs).reshape(-1, 2),
                         rng.uniform(-3, 3.5, (12000, 1))], 1)
    sf = np.arange(12000).reshape(-1, 3)
    clear = grid.clear_above(sv, sf, 1e-9)
    assert 0.05 < clear.mean() < 0.95
    # brute force: the target's height under points of each clear triangle
    w = rng.dirichlet([1, 1, 1], 30)
    for f in np.nonzero(clear)[0][:400]:
        p = w @ sv[sf[f]]
        assert _target_height(tv, tf, p[:, :2]).max() < p[:, 2].min() + 1e-12
    # a triangle seen from below is never clear
    flipped = grid.clear_above(sv, sf[:, ::-1], 1e-9)
    assert not flipped[_ccw(sv, sf)].any()


def _ccw(v, f):
    e1, e2 = v[f[:, 1], :2] - v[f[:, 0], :2], v[f[:, 2], :2] - v[f[:, 0], :2]
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0


def _target_height(tv, tf, pts):
    """Highest target triangle over each point (-inf where none)."""
    out = np.full(len(pts), -np.inf)
    A, B, C = tv[tf[:, 0]], tv[tf[:, 1]], tv[tf[:, 2]]
    det = (B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (C[:, 0] - A[:, 0]) * (B[:, 1] - A[:, 1])
    for i, (px, py) in enumerate(pts):
        l1 = ((px - A[:, 0]) * (C[:, 1] - A[:, 1]) - (C[:, 0] - A[:, 0]) * (py - A[:, 1])) / det
        l2 = ((B[:, 0] - A[:, 0]) * (py - A[:, 1]) - (px - A[:, 0]) * (B[:, 1] - A[:, 1])) / det
        inside = (l1 >= -1e-12) & (l2 >= -1e-12) & (l1 + l2 <= 1 + 1e-12)
        if inside.any():
            zz = A[:, 2] + l1 * (B[:, 2] - A[:, 2]) + l2 * (C[:, 2] - A[:, 2])
            out[i] = zz[inside].max()
    return out


def test_nested_rtin_bound_holds_at_every_sample():
    rng = np.random.default_rng(11)
    n = 129
    yy, xx = np.mgrid[0:n, 0:n] / n
    z = 30 * np.exp(-((xx - 0.5) ** 2 + (yy - 0.4) ** 2) / 0.08) + rng.normal(0, 0.02, (n, n))
    cells = np.ones((n - 1, n - 1), bool)
    fine = np.zeros_like(cells)
    fine[60:64, 10:90] = True  # a band kept at full resolution
    for tol in (0.05, 0.5):
        exact = rtin_triangles(z, tol, cells=cells, fine=fine)
        nested = rtin_triangles(z, tol, cells=cells, fine=fine, nested=True)
        assert len(exact) <= len(nested) < 0.6 * 2 * (n - 1) ** 2
        for tri in (exact, nested):
            assert _max_interp_error(z, tri) <= tol + 1e-9
        # the band stays at full resolution: its cells' corners are all vertices
        used = np.zeros(n * n, bool)
        used[nested.ravel()] = True
        assert used.reshape(n, n)[60:65, 10:91].all()


def _max_interp_error(z, tri):
    """Largest |plane - z| over the grid points inside each triangle (row * w + column)."""
    h, w = z.shape
    r, c = np.divmod(tri, w)
    worst = 0.0
    for k in range(len(tri)):
        ys, xs = r[k], c[k]
        r0, r1, c0, c1 = ys.min(), ys.max(), xs.min(), xs.max()
        gy, gx = np.mgrid[r0:r1 + 1, c0:c1 + 1]
        det = (xs[1] - xs[0]) * (ys[2] - ys[0]) - (xs[2] - xs[0]) * (ys[1] - ys[0])
        l1 = ((gx - xs[0]) * (ys[2] - ys[0]) - (xs[2] - xs[0]) * (gy - ys[0])) / det
        l2 = ((xs[1] - xs[0]) * (gy - ys[0]) - (gx - xs[0]) * (ys[1] - ys[0])) / det
        inside = (l1 >= -1e-9) & (l2 >= -1e-9) & (l1 + l2 <= 1 + 1e-9)
        za, zb, zc = z[ys[0], xs[0]], z[ys[1], xs[1]], z[ys[2], xs[2]]
        plane = za + l1 * (zb - za) + l2 * (zc - za)
        worst = max(worst, float(np.abs(plane - z[gy, gx])[inside].max()))
    return worst


def test_rtin_finest_level_from_cell_classes_matches_the_general_measure(monkeypatch):
    """On a uniform grid RTIN's finest level is computed from the cells' classes alone; the
    general measure over every covered sample decides the same triangles."""
    from nodes.mesh import rtin

    def general(err, n, z, hp, wp, cls, tol, nested, b0, b1, c0, c1):
        sat_fine, sat_any = np.zeros((hp, wp), np.int64), np.zeros((hp, wp), np.int64)
        sat_fine[1:, 1:] = (cls == 2).cumsum(0).cumsum(1)
        sat_any[1:, 1:] = (cls > 0).cumsum(0).cumsum(1)
        xs, ys = np.arange(wp, dtype=float), np.arange(hp, dtype=float)
        for diagonal in (False, True):
            rtin._rtin_level(err, n, 2, diagonal, z, xs, ys, hp, wp, sat_fine, sat_any, False,
                             tol, nested, b0, b1, c0, c1)

    rng = np.random.default_rng(2)
    h, w = 70, 90
    yy, xx = np.mgrid[0:h, 0:w]
    z = np.sin(xx / 5.0) * np.cos(yy / 7.0) * 3 + rng.normal(0, 0.01, (h, w))
    inside = (xx - 45) ** 2 / 40.0 ** 2 + (yy - 35) ** 2 / 30.0 ** 2 < 1
    cells = inside[1:, 1:] & inside[:-1, 1:] & inside[1:, :-1] & inside[:-1, :-1]
    edge = np.zeros_like(cells)
    edge[1:-1, 1:-1] = cells[1:-1, 1:-1] & ~(cells[:-2, 1:-1] & cells[2:, 1:-1]
                                             & cells[1:-1, :-2] & cells[1:-1, 2:])
    for nested in (False, True):
        for tol in (0.02, 0.3):
            fast = rtin_triangles(z, tol, cells=cells & ~edge, fine=edge, nested=nested)
            with monkeypatch.context() as m:
                m.setattr(rtin, "_rtin_level2", general)
                slow = rtin_triangles(z, tol, cells=cells & ~edge, fine=edge, nested=nested)
            key = np.sort(np.sort(fast, 1), 0)
            assert len(fast) == len(slow) and np.array_equal(key, np.sort(np.sort(slow, 1), 0))


def test_clearance_grid_stays_bounded():
    pts = np.array([[0.0, 0.0, 0.0], [1e5, 3.0, 0.0]])
    grid = Grid.over(pts, 1e-3)
    assert max(grid.env.shape) <= 4096 + 4
    assert grid.x0 <= 0.0 and grid.x0 + grid.env.shape[1] * grid.cs >= 1e5


def test_parallel_raster_gives_the_same_bits_whatever_its_bands():
    # the top raster splits its rows into one band per thread: each grid point still meets
    # the triangles in the same order, so the heights and the winning triangles never change
    from nodes.mesh import raster as raster_mod

    rng = np.random.default_rng(3)
    verts = np.ascontiguousarray(rng.random((400, 3)) * 10)
    faces = np.ascontiguousarray(rng.integers(0, 400, (3000, 3)))
    faces[::7] = faces[::7, ::-1]  # some facing down
    verts[::5, 2] = 3.0  # ties between triangles
    results = []
    for nb in (1, 2, 3, 97):
        out, ids = np.full((97, 113), -np.inf), np.full((97, 113), -1, np.int64)
        raster_mod._raster_top(verts, faces, 0.1, 9.9, 0.09, 97, 113, out, ids, nb,
                               np.zeros(97, np.int64), np.full(97, 112, np.int64))
        results.append((out, ids))
    assert np.isfinite(results[0][0]).mean() > 0.5
    for out, ids in results[1:]:
        assert np.array_equal(out, results[0][0]) and np.array_equal(ids, results[0][1])


def test_raster_rows_limit_each_row_to_its_wanted_span():
    # wrap_mesh rasters only from each row's first wanted sample to its last: the same bits
    # there as the whole raster, the rest untouched
    from nodes.mesh.raster import raster_top

    rng = np.random.default_rng(5)
    verts = np.ascontiguousarray(rng.random((300, 3)) * 10)
    faces = np.ascontiguousarray(rng.integers(0, 300, (2000, 3)))
    want = rng.random((61, 70)) < 0.02
    want[10:20] = False  # rows with nothing wanted
    full, fid = np.full((61, 70), -np.inf), np.full((61, 70), -1, np.int64)
    raster_top(verts, faces, 0.1, 9.9, 0.14, 61, 70, full, fid)
    part, pid = np.full((61, 70), -np.inf), np.full((61, 70), -1, np.int64)
    raster_top(verts, faces, 0.1, 9.9, 0.14, 61, 70, part, pid, rows=want)
    cols = np.arange(70)
    span = np.zeros_like(want)
    for r in range(61):
        if want[r].any():
            span[r] = (cols >= cols[want[r]].min()) & (cols <= cols[want[r]].max())
    assert np.isfinite(full[span]).mean() > 0.5 and span.sum() > 500
    assert np.array_equal(part[span], full[span]) and np.array_equal(pid[span], fid[span])
    assert np.all(part[~span] == -np.inf) and np.all(pid[~span] == -1)


def test_clearance_envelope_is_the_same_whatever_its_bands():
    # the envelope splits the grid's rows into one band per thread; each cell keeps the
    # largest bound, so any split gives the same grid
    from nodes.mesh import clearance

    rng = np.random.default_rng(11)
    verts = np.ascontiguousarray(rng.random((500, 3)) * [20.0, 15.0, 4.0])
    faces = np.ascontiguousarray(rng.integers(0, 500, (1500, 3)))
    grid = Grid.over(verts, 0.3)
    envs = []
    for nb in (1, 2, 3, 7):
        env = np.full_like(grid.env, -np.inf)
        clearance._envelope(verts, faces, grid.x0, grid.y0, grid.cs, env, nb)
        envs.append(env)
    assert np.isfinite(envs[0]).mean() > 0.5
    for env in envs[1:]:
        assert np.array_equal(env, envs[0])


def test_clear_sheet_leaves_out_only_target_triangles_that_cannot_matter(monkeypatch):
    # the target's triangles below every sheet point (the vase's far side) are left out of
    # the envelope: the clear triangles are exactly those found with all of them in
    got = {}
    real = unite_mod.unite

    def spy(*a, **k):
        a = list(a)
        a[5] = unite_mod._ready(a[5])
        got["args"] = a
        return real(*a, **k)

    monkeypatch.setattr("nodes.mesh.wrap.unite", spy)
    z, mask = _relief(90)
    wrap_mesh(relief_depths(z, mask, 2.0), mask, _vase(), [0, 1, 0], [0.0, 0.0, 45.0], 40.0,
              1.5)
    obj_v, obj_f, outer, inner, sheet, inner_f, seg, R, c, spacing, _ = got["args"]
    local = (obj_v - c) @ R.T
    below = local[:, 2][obj_f].max(1) < outer[:, 2].min() - 1e-3 * spacing
    assert below.mean() > 0.2  # the far side is really left out
    clear = unite_mod._clear_sheet(outer, inner, sheet, inner_f, seg, local, obj_f, spacing)
    grid = Grid.over(outer, spacing)
    grid.envelope(local, obj_f)
    grid.envelope(inner, inner_f)
    a, b = seg[:, 0], seg[:, 1]
    quads = np.stack([outer[a], outer[b], inner[a], inner[b]], 1).reshape(-1, 3)
    k = 4 * np.arange(len(seg))[:, None]
    grid.envelope(quads, np.concatenate([k + [1, 0, 2], k + [1, 2, 3]]))
    every = grid.clear_above(outer, sheet, 1e-3 * spacing)
    assert every.mean() > 0.3 and np.array_equal(clear, every)


def test_a_failure_in_the_helper_thread_is_not_blamed_on_the_target(monkeypatch):
    """The inner side is triangulated by a second thread and awaited inside the union: a bug
    there surfaces as itself, not as the user error of a shell that is no solid."""
    import nodes.mesh.wrap as wrap_mod
    from graph.errors import InputDataError

    z, mask = _relief(40)
    z_mm = relief_depths(z, mask, 3.0)
    vase = _vase()
    center = np.array([0.0, 0.0, 45.0])

    def broken(*a, **k):
        raise ValueError("a bug in the inner side")

    monkeypatch.setattr(wrap_mod, "_inner_side", broken)
    with pytest.raises(ValueError, match="a bug in the inner side") as got:
        wrap_mesh(z_mm, mask, vase, [0, 1, 0], center, 40.0, 1.5)
    assert not isinstance(got.value, InputDataError)
    # the shell that is no solid stays the user's error, naming the target
    monkeypatch.undo()

    def not_solid(*a, **k):
        raise unite_mod.ShellNotSolid("the relief's shell is not a solid (test)")

    monkeypatch.setattr(wrap_mod, "unite", not_solid)
    with pytest.raises(InputDataError, match="not a solid") as got:
        wrap_mesh(z_mm, mask, vase, [0, 1, 0], center, 40.0, 1.5)
    assert got.value.field == "target"


def test_the_solid_is_the_same_with_one_numba_thread_or_two():
    """The parallel kernels (raster, normals, clearance) write their own rows or keep maxima:
    the solid's bytes do not depend on how many threads run them."""
    import numba

    z, mask = _relief(64, 80)
    z_mm = relief_depths(z, mask, 3.0)
    vase = _vase()
    center = np.array([0.0, 0.0, 45.0])
    before = numba.get_num_threads()
    try:
        out = {}
        for n in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(n)
            m = wrap_mesh(z_mm, mask, vase, [0.3, 1, 0.2], center, 40.0, 1.5)
            out[n] = (np.asarray(m.vertices).tobytes(), np.asarray(m.faces).tobytes())
    finally:
        numba.set_num_threads(before)
    assert len(set(out.values())) == 1
    _tm(m)


def _grid_sheet(n):
    """An n x n vertex grid sheet (counter-clockwise from +z), its outline (the sheet on its
    left) and the two triangles of each cell."""
    ids = np.arange(n * n).reshape(n, n)  # row r at y = r
    a, b, c, d = ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:], ids[1:, :-1]
    sheet = np.stack([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], -2).reshape(-1, 3)
    ring = np.concatenate([ids[0, :-1], ids[:-1, -1], ids[-1, :0:-1], ids[:0:-1, 0]])
    seg = np.stack([ring, np.roll(ring, -1)], 1)
    return sheet, seg, ids


def test_clear_part_leaves_out_triangles_at_pinched_vertices_and_finds_its_boundary():
    """S must be bounded by simple loops: clear triangles meeting others only at a corner are
    left out (with whatever else touches that corner); S's boundary (S on its left) is that of
    the triangles kept, computed here from their edges alone."""
    n = 7
    sheet, seg, ids = _grid_sheet(n)
    cell = lambda r, q: [2 * ((n - 1) * r + q), 2 * ((n - 1) * r + q) + 1]  # noqa: E731
    clear = np.zeros(len(sheet), bool)
    for r in range(0, 3):  # a block of 3 x 3 cells along the outline
        for q in range(0, 3):
            clear[cell(r, q)] = True
    clear[cell(3, 3)] = True  # touching the block at its corner alone: a bow tie
    clear[cell(5, 5)] = True  # alone, touching nothing
    got, edges = unite_mod._clear_part(sheet, clear.copy(), n * n, seg)
    assert not got[cell(3, 3)].any()  # the bow tie's second half is out...
    assert got[cell(5, 5)].all()
    pinch = ids[3, 3]
    assert not got[np.any(sheet == pinch, 1)].any()  # ...and every triangle at its corner
    assert (got <= clear).all() and got.sum() == clear.sum() - 4  # two cells at the corner
    # S's boundary: the directed edges of its triangles whose reverse it lacks
    e = np.concatenate([sheet[got][:, [0, 1]], sheet[got][:, [1, 2]], sheet[got][:, [2, 0]]])
    fwd = set(map(tuple, e.tolist()))
    want = sorted(p for p in fwd if p[::-1] not in fwd)
    assert sorted(map(tuple, edges.tolist())) == want
    assert np.bincount(edges[:, 0]).max() == 1  # simple loops: one edge leaves each vertex
