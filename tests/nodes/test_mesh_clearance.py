"""The clearance grid (nodes.mesh.clearance) against its documented contract, computed here
independently: a triangle meets a cell when it meets the cell widened by a millionth of a cell
on every side (separating axes); the envelope bounds each met cell from above by no more than
the highest corner and the plane's largest value over the widened cell, and from below by every
point of the triangle over the cell; a triangle is clear when it is counter-clockwise seen from
above, inside the grid, and above the bound of every cell it meets."""

from __future__ import annotations

import numpy as np
from nodes.mesh.clearance import Grid

CS = 0.5
PAD = 1e-6 * CS


def _met(tri, grid):
    """The cells (rows, columns; they may lie outside the grid) that the triangle (3 x 2 or
    more) meets: the closed triangle and the closed cell widened by PAD on every side share a
    point (no separating axis among the rectangle's two and the triangle's three edge
    normals)."""
    p = np.asarray(tri, np.float64)[:, :2]
    (ax, ay), (bx, by) = np.floor((p.min(0) - [grid.x0, grid.y0]) / grid.cs) - 1, \
        np.floor((p.max(0) - [grid.x0, grid.y0]) / grid.cs) + 1
    r, c = np.meshgrid(np.arange(ay, by + 1), np.arange(ax, bx + 1), indexing="ij")
    xl, xr = grid.x0 + c * grid.cs - PAD, grid.x0 + (c + 1) * grid.cs + PAD
    yl, yr = grid.y0 + r * grid.cs - PAD, grid.y0 + (r + 1) * grid.cs + PAD
    meet = (p[:, 0].max() >= xl) & (p[:, 0].min() <= xr)
    meet &= (p[:, 1].max() >= yl) & (p[:, 1].min() <= yr)
    cx, cy, hx, hy = 0.5 * (xl + xr), 0.5 * (yl + yr), 0.5 * (xr - xl), 0.5 * (yr - yl)
    for k in range(3):
        e = p[(k + 1) % 3] - p[k]
        n = np.array([-e[1], e[0]])
        if not n.any():
            continue
        proj = p @ n
        centre = cx * n[0] + cy * n[1]
        half = hx * abs(n[0]) + hy * abs(n[1])
        meet &= (proj.max() >= centre - half) & (proj.min() <= centre + half)
    return r[meet].astype(int), c[meet].astype(int)


def _triangles(rng, n, lo, hi, snap):
    """Random small triangles over [lo, hi]^2, some corners exactly on the cell lines, some
    edges horizontal or vertical, some footprints degenerate (a wall)."""
    centre = rng.uniform(lo, hi, (n, 1, 2))
    p = centre + rng.normal(0, 0.6, (n, 3, 2))
    on = rng.random((n, 3, 2)) < snap
    p = np.where(on, np.round(p / CS) * CS, p)
    flat = rng.random(n) < 0.15
    p[flat, 1, 1] = p[flat, 0, 1]
    upright = rng.random(n) < 0.1
    p[upright, 1, 0] = p[upright, 0, 0]
    wall = rng.random(n) < 0.05  # corners on one line: no plane
    p[wall, 2] = 0.5 * (p[wall, 0] + p[wall, 1])
    z = rng.uniform(-2, 2, (n, 3, 1)) + rng.normal(0, 1, (n, 1, 1))
    return np.concatenate([p, z], 2)


_T = np.linspace(0, 1, 40)[:, None]
# barycentric weights of points of a triangle: its corners, along its edges and inside
_WEIGHTS = np.concatenate([np.eye(3), np.concatenate([np.c_[1 - _T, _T, 0 * _T],
                                                      np.c_[0 * _T, 1 - _T, _T],
                                                      np.c_[_T, 0 * _T, 1 - _T]]),
                           np.random.default_rng(0).dirichlet([1, 1, 1], 300)])


def test_envelope_bounds_every_met_cell_and_no_other():
    rng = np.random.default_rng(7)
    tris = _triangles(rng, 200, 1.0, 8.0, 0.35)
    keep = (tris[..., 0].min(1) >= 0) & (tris[..., 0].max(1) <= 9)
    keep &= (tris[..., 1].min(1) >= 0) & (tris[..., 1].max(1) <= 8)
    tris = tris[keep]
    assert len(tris) > 150
    # each triangle on a tile of its own, the tiles two cells apart: one envelope call
    k = np.arange(len(tris))
    tris[..., 0] += (10.0 * (k % 16))[:, None]
    tris[..., 1] += (9.0 * (k // 16))[:, None]
    grid = Grid([0.0, 0.0], [159.0, 9.0 * (k[-1] // 16) + 8.0], CS)
    grid.envelope(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
    env = grid.env
    met = np.zeros(env.shape, bool)
    for tri in tris:
        r, q = _met(tri, grid)
        met[r, q] = True
        # never above the highest corner
        assert env[r, q].max() <= tri[:, 2].max()
        # at least every point of the triangle over the cell (a point on a cell line counts
        # for the cells on both sides)
        pts = _WEIGHTS @ tri
        fx, fy = (pts[:, 0] - grid.x0) / CS, (pts[:, 1] - grid.y0) / CS
        for cc, rr in ((np.floor(fx), np.floor(fy)), (np.ceil(fx) - 1, np.ceil(fy) - 1)):
            assert (env[rr.astype(int), cc.astype(int)] >= pts[:, 2] - 1e-12).all(), tri
        # and no more than the plane's largest value over the widened cell
        a, b, c = tri
        n = np.cross(b - a, c - a)
        if abs(n[2]) < 1e-6:
            continue
        gx, gy = -n[0] / n[2], -n[1] / n[2]
        best = np.full(len(r), -np.inf)
        for dx in (0, 1):
            for dy in (0, 1):
                x = grid.x0 + (q + dx) * CS + (2 * dx - 1) * PAD
                y = grid.y0 + (r + dy) * CS + (2 * dy - 1) * PAD
                best = np.maximum(best, a[2] + gx * (x - a[0]) + gy * (y - a[1]))
        assert (env[r, q] <= best + 1e-9).all(), tri
    # the cells raised are exactly the cells met
    assert np.array_equal(np.isfinite(env), met)


def test_envelope_is_the_plane_over_cells_inside_a_large_tilted_triangle():
    # inside the triangle the bound is the plane's largest value over the cell (at a corner),
    # to within the millionth the cells are widened by; a cell keeps the largest bound
    grid = Grid([0.0, 0.0], [10.0, 10.0], CS)
    v = np.array([[0.2, 0.3, 1.0], [9.7, 0.4, 3.0], [4.0, 9.6, -2.0],
                  [0.0, 0.0, 0.5], [10.0, 0.0, 0.5], [10.0, 10.0, 0.5]])
    grid.envelope(v, np.array([[0, 1, 2], [3, 4, 5]]))
    n = np.cross(v[1] - v[0], v[2] - v[0])
    gx, gy = -n[0] / n[2], -n[1] / n[2]
    eh, ew = grid.env.shape
    r, q = np.mgrid[0:eh, 0:ew]
    x0, y0 = grid.x0 + q * CS, grid.y0 + r * CS
    corners = [(x0 + dx, y0 + dy) for dx in (0, CS) for dy in (0, CS)]
    plane = np.max([v[0, 2] + gx * (x - v[0, 0]) + gy * (y - v[0, 1]) for x, y in corners], 0)

    def inside(tri, x, y):
        out = np.ones(x.shape, bool)
        for k in range(3):
            a, b = tri[k], tri[(k + 1) % 3]
            out &= (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) >= -1e-12
        return out

    whole1 = np.logical_and.reduce([inside(v[:3], x, y) for x, y in corners])
    whole2 = np.logical_and.reduce([inside(v[3:], x, y) for x, y in corners])
    met1, met2 = np.zeros((eh, ew), bool), np.zeros((eh, ew), bool)
    met1[_met(v[:3], grid)] = True
    met2[_met(v[3:], grid)] = True
    assert whole1.sum() > 60 and (whole2 & ~met1).sum() > 5
    want = np.where(met2, np.maximum(plane, 0.5), plane)
    np.testing.assert_allclose(grid.env[whole1], want[whole1], rtol=0, atol=1e-5)
    assert np.all(grid.env[whole2 & ~met1] == 0.5)  # a level triangle: its height exactly


def test_a_triangle_beyond_the_grid_raises_none_of_its_cells():
    grid = Grid([0.0, 0.0], [4.0, 4.0], CS)
    right = grid.x0 + grid.env.shape[1] * CS
    v = np.array([[grid.x0 - 2.0, 1.0, 5.0], [grid.x0 - 0.5 * PAD, 1.5, 5.0],
                  [grid.x0 - 1.0, 3.0, 5.0],
                  [right + 0.5 * PAD, 1.0, 5.0], [right + 2.0, 1.5, 5.0], [right + 1.0, 3.0, 5.0]])
    grid.envelope(v, np.array([[0, 1, 2], [3, 4, 5]]))
    assert np.all(grid.env == -np.inf)


def _clear_oracle(grid, v, f, margin):
    eh, ew = grid.env.shape
    out = np.zeros(len(f), bool)
    for k, tri in enumerate(v[f]):
        a, b, c = tri
        if (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]) <= 0:
            continue
        r, q = _met(tri, grid)
        if r.min() < 0 or q.min() < 0 or r.max() >= eh or q.max() >= ew:
            continue  # beyond the grid: unknown
        out[k] = bool((grid.env[r, q] < tri[:, 2].min() - margin).all())
    return out


def test_clear_above_is_the_documented_test_over_the_met_cells():
    margin = 0.2
    rng = np.random.default_rng(3)
    grid = Grid([0.0, 0.0], [9.0, 8.0], CS)
    eh, ew = grid.env.shape
    # the bounds so far: mostly low, some cells high, some never raised
    grid.env[:] = rng.uniform(-1.0, 0.6, (eh, ew))
    grid.env[rng.random((eh, ew)) < 0.06] = 3.0
    grid.env[rng.random((eh, ew)) < 0.1] = -np.inf
    tris = _triangles(rng, 1000, -1.0, 10.5, 0.35)
    tris[..., 2] = rng.uniform(0.3, 1.5, tris.shape[:2])
    v = tris.reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    got = grid.clear_above(v, f, margin)
    want = _clear_oracle(grid, v, f, margin)
    assert 0.04 < want.mean() < 0.6
    assert np.array_equal(got, want)
    # the same triangles turned over are seen from below: never clear
    assert not grid.clear_above(v, f[:, ::-1], margin)[want].any()


def test_grid_over_points_has_a_margin_of_one_to_three_cells():
    rng = np.random.default_rng(1)
    for _ in range(20):
        pts = rng.uniform(-50, 50, (30, 3)) * rng.uniform(0.01, 1, 3)
        cs = float(rng.uniform(0.05, 2.0))
        grid = Grid.over(pts, cs)
        lo, hi = pts[:, :2].min(0), pts[:, :2].max(0)
        eh, ew = grid.env.shape
        assert grid.cs == cs and np.all(grid.env == -np.inf)
        for o, n, a, b in ((grid.x0, ew, lo[0], hi[0]), (grid.y0, eh, lo[1], hi[1])):
            assert o <= a - cs + 1e-9 and o + n * cs >= b + cs - 1e-9
            assert o > a - 3 * cs and o + n * cs < b + 3 * cs


def test_envelope_does_not_depend_on_where_the_triangles_lie():
    # the same triangles moved by whole cells far from the origin bound the same cells by
    # the same heights, a thin sliver (its plane barely defined) included
    rng = np.random.default_rng(12)
    tris = _triangles(rng, 40, 1.0, 5.0, 0.3)
    sliver = np.array([[[1.1, 3.1, 1.1], [3.9, 3.1, 3.9], [2.5, 3.1 + 4e-9, 2.5]]])
    tris = np.concatenate([tris, sliver])
    f = np.arange(3 * len(tris)).reshape(-1, 3)
    near = Grid([0.0, 0.0], [6.0, 6.0], CS)
    near.envelope(tris.reshape(-1, 3), f)
    for shift in ([0.0, 400.0], [-300.0, 0.0], [250.0, -150.0]):
        moved = tris + [shift[0], shift[1], 0.0]
        far = Grid(shift, [shift[0] + 6.0, shift[1] + 6.0], CS)
        far.envelope(moved.reshape(-1, 3), f)
        assert np.array_equal(np.isfinite(far.env), np.isfinite(near.env))
        np.testing.assert_allclose(far.env[np.isfinite(far.env)],
                                   near.env[np.isfinite(near.env)], rtol=0, atol=1e-6)
    # the sliver's cells along it hold its plane (z = x), not only its highest corner
    one = Grid([0.0, 0.0], [6.0, 6.0], CS)
    one.envelope(sliver[0], np.array([[0, 1, 2]]))
    r, q = np.nonzero(np.isfinite(one.env))
    right = one.x0 + (q + 1) * CS
    np.testing.assert_allclose(one.env[r, q], np.minimum(right, 3.9), atol=1e-5)
