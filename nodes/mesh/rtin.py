"""The RTIN simplifier: an adaptive height-field triangulation with a bounded vertical error.

A right-triangulated irregular network (:func:`rtin_triangles`): the square of side 2^k covering
the grid is split recursively at hypotenuse midpoints, and a triangle is kept whole only when
the plane through its corners is within the tolerance of EVERY height sample it covers, so the
vertical bound holds by construction at all pixel centres. On a plate
(:func:`plate_adaptive`) the grid's far edges are clipped rather than refined, so any picture
size costs the same; the heights past them are read with clamped indices rather than padded,
and each split point keeps only whether its error exceeds the tolerance (one byte), so that
the plate needs little memory beyond the heights themselves. Measured against manifold3d's
edge-collapse simplification (``Manifold.simplify``, bench/bench_mesh.py): manifold3d bounds
how far the surface moves in 3D, not vertically, overshot the asked vertical error about
twofold, kept more triangles and took over ten times as long.
"""

from __future__ import annotations

import numpy as np

from graph.types import Mesh

from ..jit import njit, prange
from .topology import close_top, edges_used_once, face_edges

# numba kernels (compiled on first use, see nodes.jit)


@njit(cache=True)
def _count(sat, xmin, ymin, xmax, ymax):
    """Flagged cells among columns xmin..xmax-1, rows ymin..ymax-1 (summed-area table)."""
    return sat[ymax, xmax] - sat[ymin, xmax] - sat[ymax, xmin] + sat[ymin, xmin]


@njit(cache=True)
def _outside(ax, ay, bx, by, cx, cy, hp, wp, sat_any):
    """True when the triangle's bounding box holds no cell of the surface (``sat_any``: its
    summed-area table; an empty table stands for every cell of the grid)."""
    xmin, ymin = min(ax, bx, cx), min(ay, by, cy)
    if xmin >= wp - 1 or ymin >= hp - 1:
        return True
    xmax, ymax = min(max(ax, bx, cx), wp - 1), min(max(ay, by, cy), hp - 1)
    if sat_any.size == 0:  # the count would be (xmax - xmin) * (ymax - ymin)
        return xmax == xmin or ymax == ymin
    return _count(sat_any, xmin, ymin, xmax, ymax) == 0


@njit(cache=True)
def _z_at(z, x, y):
    """The height at grid point (x, y), its row and column clamped to the grid."""
    return z[min(y, z.shape[0] - 1), min(x, z.shape[1] - 1)]


@njit(cache=True)
def _tri_error(ax, ay, bx, by, cx, cy, z, xs, ys, hp, wp, sat_fine, sat_any, clip, tol):
    """Largest vertical distance between the plane through a, b, c and the grid heights at
    the grid points in the triangle (positions xs[column], ys[row]: the border ring is closer
    than one spacing); inf if it overlaps a cell that must stay at full resolution, or crosses
    the grid's edge unless ``clip`` (then a corner past the edge takes the height of the
    nearest grid point, row and column clamped, and only the grid's points count); -1 if it
    covers no cell of the surface. The scan stops at the first distance over ``tol`` (the
    triangle is split whatever the rest)."""
    if _outside(ax, ay, bx, by, cx, cy, hp, wp, sat_any):
        return -1.0
    xmin, xmax = min(ax, bx, cx), max(ax, bx, cx)
    ymin, ymax = min(ay, by, cy), max(ay, by, cy)
    if xmax > wp - 1 or ymax > hp - 1:
        if not clip:
            return np.inf
        xmax, ymax = min(xmax, wp - 1), min(ymax, hp - 1)
    if _count(sat_fine, xmin, ymin, xmax, ymax) > 0:
        return np.inf
    za, zb, zc = _z_at(z, ax, ay), _z_at(z, bx, by), _z_at(z, cx, cy)
    pax, pay = xs[ax], ys[ay]
    ubx, uby = xs[bx] - pax, ys[by] - pay
    ucx, ucy = xs[cx] - pax, ys[cy] - pay
    det = ubx * ucy - ucx * uby
    eps = 1e-9 * abs(det)
    err = 0.0
    for y in range(ymin, ymax + 1):
        py = ys[y] - pay
        for x in range(xmin, xmax + 1):
            px = xs[x] - pax
            l1 = (px * ucy - ucx * py) / det  # barycentric weight of b
            l2 = (ubx * py - px * uby) / det  # of c
            if l1 >= -eps and l2 >= -eps and l1 + l2 <= 1.0 + eps:
                d = abs(za + l1 * (zb - za) + l2 * (zc - za) - z[y, x])
                if d > err:
                    err = d
                    if d > tol:
                        return err
    return err


@njit(cache=True)
def _tri_nested(ax, ay, bx, by, cx, cy, z, hp, wp, sat_fine, sat_any):
    """The nested bound's own term of a triangle: the vertical distance at its split point
    (the hypotenuse's midpoint, a grid point) between the grid height and the plane through
    a, b, c, which there is the mean of the hypotenuse's end heights (uniform grid). Its error
    is at most this plus the larger of its children's (the plane minus a child's plane is
    linear on the child, zero at two corners and this at the third). inf and -1 as in
    :func:`_tri_error` (the grid's edge is never crossed: no ``clip``)."""
    if _outside(ax, ay, bx, by, cx, cy, hp, wp, sat_any):
        return -1.0
    xmin, xmax = min(ax, bx, cx), max(ax, bx, cx)
    ymin, ymax = min(ay, by, cy), max(ay, by, cy)
    if xmax > wp - 1 or ymax > hp - 1:
        return np.inf
    if _count(sat_fine, xmin, ymin, xmax, ymax) > 0:
        return np.inf
    return abs(0.5 * (z[ay, ax] + z[by, bx]) - z[(ay + by) // 2, (ax + bx) // 2])


@njit(cache=True)
def _level_triangle(bi, bj, s, t, diagonal):
    """Corners (a, b, c: hypotenuse a-b, right angle at c) of triangle ``t`` of block
    (row bi, column bj) on the level of side ``s``: on the diagonal level the block's two
    halves (split along the diagonal that alternates with bi + bj), on the edge level the four
    triangles from its sides to its centre."""
    x0, y0 = bj * s, bi * s
    if diagonal:
        if (bi + bj) % 2 == 0:
            cx, cy = (x0 + s, y0) if t == 0 else (x0, y0 + s)
            return x0, y0, x0 + s, y0 + s, cx, cy
        cx, cy = (x0, y0) if t == 0 else (x0 + s, y0 + s)
        return x0 + s, y0, x0, y0 + s, cx, cy
    cx, cy = x0 + s // 2, y0 + s // 2
    if t == 0:
        return x0, y0, x0 + s, y0, cx, cy
    if t == 1:
        return x0 + s, y0, x0 + s, y0 + s, cx, cy
    if t == 2:
        return x0 + s, y0 + s, x0, y0 + s, cx, cy
    return x0, y0 + s, x0, y0, cx, cy


@njit(cache=True, nogil=True)
def _rtin_level(err, n, s, diagonal, z, xs, ys, hp, wp, sat_fine, sat_any, clip, tol, nested,
                b0=0, b1=-1, c0=0, c1=-1):
    """Errors of the level's triangles, stored at their split points (hypotenuse midpoints),
    each at least the errors of its two children (which makes the extraction crack-free).

    Only whether an error exceeds ``tol`` matters to the extraction: a triangle whose children
    already exceed it is not measured. ``nested``: the bound of :func:`_tri_nested` (one
    sample per triangle, on a uniform grid) instead of measuring every sample it covers.
    Blocks of rows ``b0..b1`` and columns ``c0..c1`` only (-1: to the grid's end; a block
    that meets no cell of the surface changes nothing)."""
    n1 = n + 1
    nb_x = min(n // s, (wp - 2) // s + 1)
    nb_y = min(n // s, (hp - 2) // s + 1)
    if b1 >= 0:
        nb_y = min(nb_y, b1 + 1)
    if c1 >= 0:
        nb_x = min(nb_x, c1 + 1)
    for bi in range(b0, nb_y):
        for bj in range(c0, nb_x):
            for t in range(2 if diagonal else 4):
                ax, ay, bx, by, cx, cy = _level_triangle(bi, bj, s, t, diagonal)
                m = ((ay + by) // 2) * n1 + (ax + bx) // 2
                # children (c, a, m') and (b, c, m'): split points mid(a, c), mid(b, c)
                child = -1.0
                if (ax + cx) % 2 == 0 and (ay + cy) % 2 == 0:
                    child = max(err[((ay + cy) // 2) * n1 + (ax + cx) // 2],
                                err[((by + cy) // 2) * n1 + (bx + cx) // 2])
                e = max(err[m], child)
                if e <= tol:
                    if nested:
                        te = _tri_nested(ax, ay, bx, by, cx, cy, z, hp, wp, sat_fine, sat_any)
                        if te >= 0:
                            te += max(child, 0.0)
                    else:
                        te = _tri_error(ax, ay, bx, by, cx, cy, z, xs, ys, hp, wp, sat_fine,
                                        sat_any, clip, tol)
                    if te > e:
                        e = te
                err[m] = e


@njit(cache=True)
def _plane_misses(z, za, zb, zc, l1, l2, x, y, tol):
    """Whether the plane through heights za, zb, zc, at the weights l1 (of b) and l2 (of c),
    misses the height at grid point (x, y) by more than ``tol`` (:func:`_tri_error`'s
    expression)."""
    return abs(za + l1 * (zb - za) + l2 * (zc - za) - z[y, x]) > tol


@njit(cache=True)
def _side2_exceeds(z, ax, ay, bx, by, cx, cy, diagonal, tol):
    """1 if :func:`_tri_error` exceeds ``tol``, else 0, for a triangle of a level of side 2
    inside the grid on unit spacing. It covers its corners and the midpoints of its edges that
    are grid points only (the hypotenuse's; on the diagonal level, the legs' too), where the
    weights of b and c are exact in floating point: 0 and 0 at a, 1 and 0 at b, 0 and 1 at c,
    1/2 and 0 between a and b, 0 and 1/2 between a and c, 1/2 and 1/2 between b and c. Each
    distance is then :func:`_tri_error`'s, rounding included (at a it is 0)."""
    za, zb, zc = z[ay, ax], z[by, bx], z[cy, cx]
    if _plane_misses(z, za, zb, zc, 0.5, 0.0, (ax + bx) // 2, (ay + by) // 2, tol) or \
            _plane_misses(z, za, zb, zc, 1.0, 0.0, bx, by, tol) or \
            _plane_misses(z, za, zb, zc, 0.0, 1.0, cx, cy, tol):
        return 1
    if diagonal and (_plane_misses(z, za, zb, zc, 0.0, 0.5, (ax + cx) // 2, (ay + cy) // 2, tol)
                     or _plane_misses(z, za, zb, zc, 0.5, 0.5, (bx + cx) // 2, (by + cy) // 2,
                                      tol)):
        return 1
    return 0


@njit(cache=True, nogil=True, parallel=True)
def _split_level(split, n, s, diagonal, z, xs, hp, wp, sat_fine, sat_any, tol):
    """:func:`_rtin_level` clipped at the grid's far edges and measured at every sample,
    keeping of each error only whether it exceeds ``tol`` (``split``: 1 if so, else 0, at the
    split points), which is all that the extraction and the next levels ask of it: the max of
    errors exceeds tol when one of them does, and a triangle is measured only when neither
    its own entry nor its children's exceeds it. ``xs``: the positions 0, 1, 2, ... of rows
    and columns alike (one spacing); the triangles of side 2 inside the grid are measured by
    :func:`_side2_exceeds`.

    Rows of blocks run side by side. Two triangles of a level may share a split point (a
    block's diagonal, or the side between two blocks); a flag is only ever set, never
    cleared, so it ends as the OR of both in any order, and a triangle that finds it set
    already just skips its measure. Children belong to the level before, complete."""
    n1 = n + 1
    nb_x = min(n // s, (wp - 2) // s + 1)
    nb_y = min(n // s, (hp - 2) // s + 1)
    for bi in prange(nb_y):
        for bj in range(nb_x):
            inside = (bj + 1) * s <= wp - 1 and (bi + 1) * s <= hp - 1
            for t in range(2 if diagonal else 4):
                ax, ay, bx, by, cx, cy = _level_triangle(bi, bj, s, t, diagonal)
                m = ((ay + by) // 2) * n1 + (ax + bx) // 2
                f = split[m]
                if (ax + cx) % 2 == 0 and (ay + cy) % 2 == 0:
                    f |= split[((ay + cy) // 2) * n1 + (ax + cx) // 2]
                    f |= split[((by + cy) // 2) * n1 + (bx + cx) // 2]
                if f == 0:
                    if s == 2 and inside and sat_any.size == 0 and \
                            _count(sat_fine, min(ax, bx, cx), min(ay, by, cy),
                                   max(ax, bx, cx), max(ay, by, cy)) == 0:
                        f = _side2_exceeds(z, ax, ay, bx, by, cx, cy, diagonal, tol)
                    elif _tri_error(ax, ay, bx, by, cx, cy, z, xs, xs, hp, wp, sat_fine,
                                    sat_any, True, tol) > tol:
                        f = 1
                if f:
                    split[m] = 1


@njit(cache=True)
def _flags2(cls, x0, x1, y0, y1, hp, wp):
    """:func:`_tri_error`'s -1 and inf, else 0, for a triangle of the finest level whose box
    spans columns x0..x1 and rows y0..y1 (grid points), from the cells' classes (0 none,
    1 surface, 2 kept at full resolution)."""
    if x0 >= wp - 1 or y0 >= hp - 1:
        return -1.0
    seen, fine = False, False
    for r in range(y0, min(y1, hp - 1)):
        for q in range(x0, min(x1, wp - 1)):
            seen |= cls[r, q] > 0
            fine |= cls[r, q] == 2
    if not seen:
        return -1.0
    if x1 > wp - 1 or y1 > hp - 1 or fine:
        return np.inf
    return 0.0


@njit(cache=True)
def _put2(err, m, own, child, flag, tol, nested):
    e = max(err[m], child)
    if e <= tol:
        te = flag if flag != 0.0 else own + (max(child, 0.0) if nested else 0.0)
        e = max(e, te)
    err[m] = e


@njit(cache=True, nogil=True)
def _rtin_level2(err, n, z, hp, wp, cls, tol, nested, b0, b1, c0, c1):
    """Both levels of side 2 of :func:`_rtin_level` on a uniform grid, where a triangle
    covers no more samples than its corners and its split point (and, on the diagonal level,
    its legs' split points, measured by its children): the plane there is the mean of the
    hypotenuse's ends, exactly as in the nested bound. Blocks ``b0..b1`` x ``c0..c1``."""
    n1 = n + 1
    nb = n // 2
    b1, c1 = min(b1, nb - 1), min(c1, nb - 1)
    for bi in range(b0, b1 + 1):  # the edge level: each block's four sides
        y0 = 2 * bi
        for bj in range(c0, c1 + 1):
            x0 = 2 * bj
            for t in range(4):
                if t == 0:
                    f = _flags2(cls, x0, x0 + 2, y0, y0 + 1, hp, wp)
                    my, mx, ay, ax, by, bx = y0, x0 + 1, y0, x0, y0, x0 + 2
                elif t == 1:
                    f = _flags2(cls, x0 + 1, x0 + 2, y0, y0 + 2, hp, wp)
                    my, mx, ay, ax, by, bx = y0 + 1, x0 + 2, y0, x0 + 2, y0 + 2, x0 + 2
                elif t == 2:
                    f = _flags2(cls, x0, x0 + 2, y0 + 1, y0 + 2, hp, wp)
                    my, mx, ay, ax, by, bx = y0 + 2, x0 + 1, y0 + 2, x0, y0 + 2, x0 + 2
                else:
                    f = _flags2(cls, x0, x0 + 1, y0, y0 + 2, hp, wp)
                    my, mx, ay, ax, by, bx = y0 + 1, x0, y0, x0, y0 + 2, x0
                own = 0.0
                if f == 0.0:
                    own = abs(0.5 * (z[ay, ax] + z[by, bx]) - z[my, mx])
                _put2(err, my * n1 + mx, own, -1.0, f, tol, nested)
    for bi in range(b0, b1 + 1):  # the diagonal level: each block's two halves
        y0 = 2 * bi
        for bj in range(c0, c1 + 1):
            x0 = 2 * bj
            f = _flags2(cls, x0, x0 + 2, y0, y0 + 2, hp, wp)
            m = (y0 + 1) * n1 + x0 + 1
            top, bottom = err[y0 * n1 + x0 + 1], err[(y0 + 2) * n1 + x0 + 1]
            left, right = err[(y0 + 1) * n1 + x0], err[(y0 + 1) * n1 + x0 + 2]
            own = 0.0
            if (bi + bj) % 2 == 0:
                if f == 0.0:
                    own = abs(0.5 * (z[y0, x0] + z[y0 + 2, x0 + 2]) - z[y0 + 1, x0 + 1])
                _put2(err, m, own, max(top, right), f, tol, nested)
                _put2(err, m, own, max(bottom, left), f, tol, nested)
            else:
                if f == 0.0:
                    own = abs(0.5 * (z[y0, x0 + 2] + z[y0 + 2, x0]) - z[y0 + 1, x0 + 1])
                _put2(err, m, own, max(top, left), f, tol, nested)
                _put2(err, m, own, max(bottom, right), f, tol, nested)


@njit(cache=True, nogil=True)
def _summed_areas(cells, fine, sat_fine, sat_any):
    """Summed-area tables (one row and column larger) of ``fine`` and ``cells | fine``."""
    hp, wp = sat_fine.shape
    for q in range(wp):
        sat_fine[0, q] = 0
        sat_any[0, q] = 0
    for r in range(1, hp):
        rf, ra = 0, 0
        sat_fine[r, 0] = 0
        sat_any[r, 0] = 0
        for q in range(1, wp):
            f = fine[r - 1, q - 1]
            rf += f
            ra += f or cells[r - 1, q - 1]
            sat_fine[r, q] = sat_fine[r - 1, q] + rf
            sat_any[r, q] = sat_any[r - 1, q] + ra
    return


@njit(cache=True, nogil=True)
def _rtin_extract(err, n, tol, hp, wp, cells, sat_any, out):
    """Walk the hierarchy from the two top triangles; emit a triangle when its error is within
    ``tol``, or when it is a grid half-cell of one of ``cells``. Triangles are (a, b, c) with
    hypotenuse a-b; written counter-clockwise seen from above (y up = -row) as rows
    (ax, ay, bx, by, cx, cy) of ``out``, as many as it holds; returns their number (all of
    them, so that a call with too small an ``out`` tells the size it needs)."""
    n1 = n + 1
    stack = np.empty((64, 6), dtype=np.int64)
    stack[0] = (0, 0, n, n, n, 0)
    stack[1] = (n, n, 0, 0, 0, n)
    top = 2
    k = 0
    while top > 0:
        top -= 1
        ax, ay, bx, by, cx, cy = stack[top]
        if _outside(ax, ay, bx, by, cx, cy, hp, wp, sat_any):
            continue
        if (ax + bx) % 2 == 0 and (ay + by) % 2 == 0:
            mx, my = (ax + bx) // 2, (ay + by) // 2
            if err[my * n1 + mx] > tol:
                stack[top] = (cx, cy, ax, ay, mx, my)
                stack[top + 1] = (bx, by, cx, cy, mx, my)
                top += 2
                continue
        else:  # a half-cell: keep it where the cell is kept
            if not cells[min(ay, by, cy), min(ax, bx, cx)]:
                continue
        # orientation: counter-clockwise with y up is clockwise in (column, row)
        cross = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if cross > 0:
            bx, by, cx, cy = cx, cy, bx, by
        if k < out.shape[0]:
            out[k, 0], out[k, 1], out[k, 2] = ax, ay, bx
            out[k, 3], out[k, 4], out[k, 5] = by, cx, cy
        k += 1
    return k


@njit(cache=True)
def _clip_to_grid(tris, X, Y, z, faces, zright, zbottom):
    """Clip triangles (rows ax, ay, bx, by, cx, cy) to the grid [0, X] x [0, Y] of heights z
    (corners past its edge read with clamped indices) and fan the pieces. RTIN edges are
    axis-aligned or diagonal, so every crossing with a grid line is a grid point; its height
    is the triangle's plane there (linear along the crossed edge, so the two triangles sharing
    that edge agree). Writes faces (flat ids row * (X + 1) + column) and the heights of the
    pieces' points on the grid's far edges, the last one written winning: ``zright[row]`` at
    column X, ``zbottom[column]`` at row Y (the others are corners, at their grid height);
    returns the number of faces."""
    w1 = X + 1
    px = np.empty(8, np.int64)
    py = np.empty(8, np.int64)
    pz = np.empty(8)
    qx = np.empty(8, np.int64)
    qy = np.empty(8, np.int64)
    qz = np.empty(8)
    m = 0
    for t in range(tris.shape[0]):
        if max(tris[t, 0], tris[t, 2], tris[t, 4]) < X and max(tris[t, 1], tris[t, 3],
                                                                tris[t, 5]) < Y:
            # inside the grid, clear of its far edges: nothing to clip or record
            faces[m, 0] = tris[t, 1] * w1 + tris[t, 0]
            faces[m, 1] = tris[t, 3] * w1 + tris[t, 2]
            faces[m, 2] = tris[t, 5] * w1 + tris[t, 4]
            m += 1
            continue
        cnt = 3
        for i in range(3):
            px[i], py[i] = tris[t, 2 * i], tris[t, 2 * i + 1]
            pz[i] = _z_at(z, px[i], py[i])
        for axis in range(2):
            lim = X if axis == 0 else Y
            k = 0
            for i in range(cnt):
                j = (i + 1) % cnt
                pi = px[i] if axis == 0 else py[i]
                pj = px[j] if axis == 0 else py[j]
                if pi <= lim:
                    qx[k], qy[k], qz[k] = px[i], py[i], pz[i]
                    k += 1
                if (pi <= lim) != (pj <= lim):
                    f = (lim - pi) / (pj - pi)
                    if axis == 0:
                        qx[k] = lim
                        qy[k] = py[i] + (py[j] - py[i]) * (lim - pi) // (pj - pi)
                    else:
                        qy[k] = lim
                        qx[k] = px[i] + (px[j] - px[i]) * (lim - pi) // (pj - pi)
                    qz[k] = pz[i] + f * (pz[j] - pz[i])
                    k += 1
            cnt = 0
            for i in range(k):  # drop repeated points
                j = (i + k - 1) % k
                if k > 1 and qx[i] == qx[j] and qy[i] == qy[j]:
                    continue
                px[cnt], py[cnt], pz[cnt] = qx[i], qy[i], qz[i]
                cnt += 1
        for i in range(cnt):
            if px[i] == X:
                zright[py[i]] = pz[i]
            elif py[i] == Y:
                zbottom[px[i]] = pz[i]
        for i in range(1, cnt - 1):
            area = (px[i] - px[0]) * (py[i + 1] - py[0]) - (py[i] - py[0]) * (px[i + 1] - px[0])
            if area == 0:
                continue
            faces[m, 0] = py[0] * w1 + px[0]
            faces[m, 1] = py[i] * w1 + px[i]
            faces[m, 2] = py[i + 1] * w1 + px[i + 1]
            m += 1
    return m


def plate_adaptive(zmm: np.ndarray, spacing: float, tol: float) -> Mesh:
    """Adaptive plate: RTIN on the pixel-centre grid (clipped at its far edges, so that sizes
    other than 2^k + 1 cost nothing extra), then the half-pixel ledge out to the picture's edge
    extruded from the grid's boundary edges, then walls and bottom."""
    z = np.ascontiguousarray(zmm, dtype=np.float64)
    h, w = z.shape
    X, Y = w - 1, h - 1
    n = 2
    while n < max(X, Y):
        n *= 2
    ints = np.int32 if (n + 1) * (n + 1) < 2**31 else np.int64  # grid ids and coordinates
    # summed-area table of the cells kept at full resolution (the highest sample's, at most
    # 2 x 2: counts <= 4); every cell is of the surface (an empty table, see _outside)
    r, c = np.unravel_index(np.argmax(z), z.shape)  # the highest sample stays a vertex
    r0, r1, c0, c1 = max(r - 1, 0), min(r + 1, Y), max(c - 1, 0), min(c + 1, X)
    sat_fine = np.multiply.outer(np.clip(np.arange(h) - r0, 0, r1 - r0).astype(np.uint8),
                                 np.clip(np.arange(w) - c0, 0, c1 - c0).astype(np.uint8))
    sat_any = np.zeros((0, 0), dtype=np.int32)
    coord = np.arange(n + 1, dtype=np.float64)
    # whether each split point's error exceeds tol (only the grid's pages are touched)
    split = np.zeros((n + 1) * (n + 1), dtype=np.uint8)
    s = 2
    while s <= n:
        for diagonal in (False, True):
            _split_level(split, n, s, diagonal, z, coord, h, w, sat_fine, sat_any, float(tol))
        s *= 2
    cells = np.broadcast_to(np.True_, (Y, X))  # every cell
    out = np.empty((0, 6), dtype=ints)
    k = _rtin_extract(split, n, 0.0, h, w, cells, sat_any, out)  # count, then write
    out = np.empty((k, 6), dtype=ints)
    _rtin_extract(split, n, 0.0, h, w, cells, sat_any, out)
    del split, sat_fine, sat_any
    faces = np.empty((3 * k + 16, 3), dtype=ints)
    zright, zbottom = np.full(h, np.nan), np.full(w, np.nan)
    m = _clip_to_grid(out, X, Y, z, faces, zright, zbottom)
    del out
    faces = faces[:m]
    used = np.zeros(h * w, dtype=bool)
    used[faces.ravel()] = True
    corners_at = [0, X, Y * w, Y * w + X]  # the grid's corners: always vertices
    if not used[corners_at].all():
        raise AssertionError("a corner of the grid is no vertex of the plate")
    ids = np.nonzero(used)[0]
    del used
    remap = np.empty(h * w, dtype=ints)  # read at the used ids only
    remap[ids] = np.arange(len(ids), dtype=ints)
    faces = remap[faces].astype(np.int64)
    corner_ids = remap[corners_at].astype(np.int64)
    del remap
    col, row = ids % w, ids // w
    zv = z.ravel()[ids]
    zv[col == X] = zright[row[col == X]]
    on_bottom = (row == Y) & (col < X)
    zv[on_bottom] = zbottom[col[on_bottom]]
    verts = np.stack([(col + 0.5) * spacing, (h - row - 0.5) * spacing, zv], 1)
    # the ledge between the outer pixel centres and the picture's edge, along the plate's
    # boundary: the edges used once among those between two vertices of the grid's border
    # (the plate covers the whole grid, so no other edge can be one)
    rim = (col == 0) | (col == X) | (row == 0) | (row == Y)
    e = face_edges(faces[rim[faces].any(1)])
    seg = edges_used_once(e[rim[e[:, 0]] & rim[e[:, 1]]], len(verts))
    del e
    a, b = seg[:, 0], seg[:, 1]
    ca, ra = col[a], row[a]
    cb, rb = col[b], row[b]
    side = np.select([(ca == 0) & (cb == 0), (ca == X) & (cb == X), (ra == 0) & (rb == 0)],
                     [0, 1, 2], 3)  # left, right, top, bottom
    keys = np.concatenate([a * 4 + side, b * 4 + side])
    ukeys, kinv = np.unique(keys, return_inverse=True)
    src, sside = ukeys // 4, ukeys % 4
    ring = verts[src].copy()
    ring[sside == 0, 0] = 0.0
    ring[sside == 1, 0] = w * spacing
    ring[sside == 2, 1] = h * spacing
    ring[sside == 3, 1] = 0.0
    nv = len(verts)
    ra_id, rb_id = nv + kinv[:len(a)], nv + kinv[len(a):]
    strips = [np.stack([ra_id, rb_id, b], 1), np.stack([ra_id, b, a], 1)]
    # the four corners: pixel corner, its two ledge points and the picture's corner
    corners = []
    extra = []
    lookup = dict(zip(ukeys.tolist(), range(len(ukeys))))
    for v, s1, s2 in zip(corner_ids.tolist(), (0, 1, 0, 1), (2, 2, 3, 3)):
        p1, p2 = nv + lookup[v * 4 + s1], nv + lookup[v * 4 + s2]
        corner = verts[v].copy()
        corner[0] = 0.0 if s1 == 0 else w * spacing
        corner[1] = h * spacing if s2 == 2 else 0.0
        cid = nv + len(ukeys) + len(extra)
        extra.append(corner)
        corners += [(v, p1, cid), (v, cid, p2)]
    allv = np.concatenate([verts, ring, np.array(extra)])
    cf = np.array(corners, dtype=np.int64)
    e1 = allv[cf[:, 1], :2] - allv[cf[:, 0], :2]
    e2 = allv[cf[:, 2], :2] - allv[cf[:, 0], :2]
    flip = (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) < 0
    cf[flip] = cf[flip][:, [0, 2, 1]]
    ledge = np.concatenate(strips + [cf])
    top_faces = np.concatenate([faces, ledge])
    # the top's boundary is the ledge's, less its inner side (the plate's boundary reversed:
    # the ledge's only edges between two vertices of the plate)
    outer = edges_used_once(face_edges(ledge), len(allv))
    outer = outer[(outer >= nv).any(1)]
    return close_top(allv, top_faces, (0.5 * w * spacing, 0.5 * h * spacing), outer)


def rtin_triangles(z: np.ndarray, tol: float, cells: np.ndarray | None = None,
                   fine: np.ndarray | None = None, xs: np.ndarray | None = None,
                   ys: np.ndarray | None = None, nested: bool = False) -> np.ndarray:
    """Adaptive triangulation of a grid height field with a bounded vertical error.

    A right-triangulated irregular network: the square of side 2^k covering the grid is split
    recursively at hypotenuse midpoints; a triangle is kept whole when the plane through its
    corners stays within ``tol`` of every grid height it covers (measured exactly, at every
    grid point), else split. Split decisions are shared across each hypotenuse and include the
    children's, so the result has no cracks or T-junctions.

    Parameters
    ----------
    z : (hp, wp) float array
        Heights at the grid points (mm).
    tol : float
        Largest vertical deviation (same unit as z).
    cells : (hp-1, wp-1) bool array, optional
        The grid cells to cover (default: all).
    fine : (hp-1, wp-1) bool array, optional
        Cells where the triangulation must stay at full resolution (two triangles per cell):
        near a silhouette cut, whose cells another triangulation fills. Cells outside ``cells``
        must be separated from those inside by ``fine`` cells.
    xs, ys : 1-D float arrays, optional
        Positions of the grid's columns and rows (default: their indices), monotonic; the
        planes are measured in these coordinates.
    nested : bool
        Bound each triangle's error by its split point's distance plus its children's bound
        (one sample per triangle, so the cost no longer grows with the triangles' areas)
        instead of measuring every sample; the bound still holds at every sample, but it
        overestimates, so more triangles are kept. Only on a uniform grid (``xs``, ``ys``
        evenly spaced); elsewhere the exact measure is used.

    Returns
    -------
    (T, 3) int64 array of flat grid indices (row * wp + column), counter-clockwise with y up.
    """
    z = np.ascontiguousarray(z, dtype=np.float64)
    hp, wp = z.shape
    xs = np.arange(wp, dtype=np.float64) if xs is None else np.asarray(xs, np.float64)
    ys = np.arange(hp, dtype=np.float64) if ys is None else np.asarray(ys, np.float64)
    uniform = all(len(a) < 3 or np.allclose(np.diff(a), a[1] - a[0], rtol=1e-9, atol=0.0)
                  for a in (xs, ys))
    nested = nested and uniform
    n = 2
    while n < max(hp, wp) - 1:
        n *= 2
    shape = (hp - 1, wp - 1)
    cells = np.ones(shape, dtype=np.bool_) if cells is None else np.asarray(cells, np.bool_)
    fine = np.zeros(shape, dtype=np.bool_) if fine is None else np.asarray(fine, np.bool_)

    sat_fine, sat_any = np.empty((hp, wp), np.int64), np.empty((hp, wp), np.int64)
    _summed_areas(cells, fine, sat_fine, sat_any)
    err = np.zeros((n + 1) * (n + 1))
    # the blocks that meet a cell (the others cover none: their errors stay 0)
    rows, cols = np.nonzero((cells | fine).any(1))[0], np.nonzero((cells | fine).any(0))[0]
    s = 2
    if uniform and len(rows):
        cls = (cells | fine).astype(np.uint8) + fine
        _rtin_level2(err, n, z, hp, wp, cls, float(tol), nested, rows[0] // 2, rows[-1] // 2,
                     cols[0] // 2, cols[-1] // 2)
        s = 4
    while s <= n and len(rows):
        for diagonal in (False, True):  # the edge level, then the diagonal one
            _rtin_level(err, n, s, diagonal, z, xs, ys, hp, wp, sat_fine, sat_any, False,
                        float(tol), nested, rows[0] // s, rows[-1] // s, cols[0] // s,
                        cols[-1] // s)
        s *= 2
    out = np.empty((2 * (hp - 1) * (wp - 1), 6), dtype=np.int64)
    k = _rtin_extract(err, n, float(tol), hp, wp, cells, sat_any, out)
    xy = out[:k]
    return xy[:, 1::2] * wp + xy[:, 0::2]
