"""Drop-cutter on the relief's triangulated top, and the surface a moving tool leaves.

The surface is the top of the mesh node's solid (:mod:`nodes.mesh`): one vertex per pixel
centre, a ring on the picture's edge repeating the nearest pixel's height, two triangles per
grid cell split along the diagonal from its lower-left to its upper-right corner. So the heights
of a toolpath agree with what a CAM program reads from the mesh node's STL.

Dropped at ``p`` the tool's tip stops at ``max over the surface under the tool of
z(q) - f(|q - p|)`` (``f`` the tool's profile, :mod:`nodes.carve.tools`). On one triangle that
function is concave (a plane less a convex function of the distance), so its maximum over the
triangle and the tool's disc lies at a vertex, on an edge (a one-dimensional concave maximum,
found in closed form and clipped to the edge's chord under the disc) or inside the facet (where
the tool's surface is parallel to the plane: a ball's centre one radius off the plane, a flat's
or a V-bit's rim on the steepest line, or the V-bit's tip) — the vertex, edge and facet tests of
CAM programs. Cells are skipped when their highest corner less the profile at their nearest
point cannot beat the best height found, first by blocks of cells; the cell the point before
rested on (points run along lines), the cell under the tip and the one under its facet's
contact point are taken first, so that the best is close from the start.

The tool moving along a straight segment leaves the lower envelope of its surfaces: at a point
``q`` the minimum over the segment of ``z(t) + f(|q - p(t)|)``, a one-dimensional convex
minimum found in closed form the same way (:func:`sweep_segments`, and :func:`clearance`, which
skips blocks of vertices that cannot rise above that envelope by more than a threshold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..jit import njit, prange
from .tools import Tool

BLOCK = 8  # cells a side of the blocks that bound the cells' heights
BAND = 512  # rows at a time where a whole-picture temporary is avoided
RUN = 256  # consecutive points dropped one after the other (each seeded by the last)


@dataclass(frozen=True)
class Surface:
    """The relief's top: vertex columns ``xs`` (mm from the left edge), rows ``vs`` (mm down
    from the top edge, so that a row index grows with ``v``) and heights ``z`` (mm above the
    bed), with the cells' and blocks' highest corners."""

    xs: np.ndarray
    vs: np.ndarray
    z: np.ndarray
    cellmax: np.ndarray
    blockmax: np.ndarray
    spacing: float

    @property
    def width_mm(self) -> float:
        return float(self.xs[-1])

    @property
    def height_mm(self) -> float:
        return float(self.vs[-1])


def relief_surface(target: np.ndarray, spacing: float) -> Surface:
    """The triangulated top of a relief (heights in mm at the pixel centres, ``spacing`` mm a
    pixel), as the mesh node builds it (module docstring)."""
    t = np.asarray(target, np.float64)
    h, w = t.shape
    z = np.ascontiguousarray(np.pad(t, 1, mode="edge"))
    xs = np.concatenate([[0.0], np.arange(w) + 0.5, [float(w)]]) * spacing
    vs = np.concatenate([[0.0], np.arange(h) + 0.5, [float(h)]]) * spacing
    cellmax = np.empty((h + 1, w + 1))
    for r0 in range(0, h + 1, BAND):  # by bands of rows: no whole-picture temporaries
        rows = cellmax[r0:r0 + BAND]
        r1 = r0 + rows.shape[0]
        np.maximum(z[r0:r1, :-1], z[r0:r1, 1:], out=rows)
        np.maximum(rows, z[r0 + 1:r1 + 1, :-1], out=rows)
        np.maximum(rows, z[r0 + 1:r1 + 1, 1:], out=rows)
    return Surface(xs, vs, z, cellmax, vertex_blocks(cellmax), float(spacing))


def drop_cutter(surface: Surface, tool: Tool, x, y) -> np.ndarray:
    """The tip heights of ``tool`` dropped onto ``surface`` at the points ``(x, y)``.

    Parameters
    ----------
    surface : Surface
    tool : Tool
    x, y : arrays of one shape
        Points in mm, x right from the plate's left edge, y up from its lower edge.

    Returns
    -------
    float64 array of that shape
        The lowest height (mm above the bed) at which the tool's tip touches the surface
        anywhere under it: the tool never cuts into the surface. -inf where nothing lies
        under the tool.
    """
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    px = np.ascontiguousarray(x.ravel())
    pv = np.ascontiguousarray(surface.height_mm - y.ravel())
    out = np.empty(px.shape[0])
    _drop(surface.xs, surface.vs, surface.z, surface.cellmax, surface.blockmax, BLOCK,
          surface.spacing, tool.code, tool.radius, tool.slope, px, pv, out)
    return out.reshape(x.shape)


def sweep_segments(shape, spacing: float, tool: Tool, start, end, out=None) -> np.ndarray:
    """The lower envelope, at the pixel centres, of the tool moved along straight segments.

    Parameters
    ----------
    shape : (H, W)
        The grid: pixel (row r, column c) at x = (c + 0.5) s, y = (H - r - 0.5) s mm.
    spacing : float
        ``s``, mm a pixel.
    tool : Tool
    start, end : (N, 3) arrays
        The segments' ends (x, y, z of the tip, mm).
    out : (H, W) float64 array, optional
        Lowered in place where a segment's tool surface passes below it; new (+inf) if None.

    Returns
    -------
    (H, W) float64 array
        At each pixel centre the lowest height of the tool's surface over every segment
        (``out``).
    """
    h, w = shape
    if out is None:
        out = np.full((h, w), np.inf)
    a = np.ascontiguousarray(start, np.float64).reshape(-1, 3)
    b = np.ascontiguousarray(end, np.float64).reshape(-1, 3)
    if a.shape[0]:
        _sweep(a, b, float(spacing), tool.code, tool.radius, tool.slope, out)
    return out


def vertex_blocks(heights: np.ndarray, nb: int = BLOCK) -> np.ndarray:
    """The highest of ``heights`` (a vertex grid) in each block of ``nb`` x ``nb`` vertices
    (float64)."""
    z = np.asarray(heights)
    n0, n1 = -(-z.shape[0] // nb), -(-z.shape[1] // nb)
    out = np.full((n0, n1), -np.inf)
    for i in range(nb):  # strided maxima: no padded copy of the grid
        for j in range(nb):
            part = z[i::nb, j::nb]
            view = out[:part.shape[0], :part.shape[1]]
            np.maximum(view, part, out=view)
    return out


def clearance(surface: Surface, tool: Tool, start, end, heights=None, *,
              threshold: float = -np.inf, blocks=None):
    """How far the tool moving along each segment dips below the surface's vertices.

    Parameters
    ----------
    surface : Surface
    tool : Tool
    start, end : (N, 3) arrays
        The segments' ends (x, y, z of the tip, mm).
    heights : array like ``surface.z``, optional
        The vertices' heights to keep clear of (``surface.z`` by default).
    threshold : float
        Only dips deeper than this are looked for: a move that dips no deeper is reported at
        or below ``threshold`` (blocks of vertices that cannot dip deeper are skipped).
    blocks : array, optional
        :func:`vertex_blocks` of those heights (computed when None).

    Returns
    -------
    excess : (N,) float64 array
        The largest ``height - tool surface`` over the vertices under each move (-inf when
        none is); > 0 where the move cuts into one.
    where : (N,) float64 array
        The fraction of the move (0..1) at which the tool is lowest over that vertex.
    """
    a = np.ascontiguousarray(start, np.float64).reshape(-1, 3)
    b = np.ascontiguousarray(end, np.float64).reshape(-1, 3)
    z = surface.z if heights is None else np.ascontiguousarray(heights, np.float64)
    zblock = vertex_blocks(z) if blocks is None else blocks
    excess = np.empty(a.shape[0])
    where = np.empty(a.shape[0])
    _clearance(surface.xs, surface.vs, z, zblock, BLOCK, surface.spacing, a, b, tool.code,
               tool.radius, tool.slope, float(threshold), excess, where)
    return excess, where


# -- kernels ----------------------------------------------------------------------------------

@njit(cache=True)
def _profile(kind, rad, slope, r):
    """The tool's profile at distance r (clipped to the radius)."""
    if r > rad:
        r = rad
    if kind == 0:
        return rad - math.sqrt(max(rad * rad - r * r, 0.0))
    if kind == 1:
        return 0.0
    return slope * r


@njit(cache=True)
def _line_best(kind, rad, slope, m, d0, h, sign):
    """The offset t along a line (from the foot of the perpendicular from the tool's axis,
    ``d0`` away; chord half-length ``h``) where ``sign * m t - f(sqrt(d0^2 + t^2))`` is
    largest, ``m`` the line's rise per mm: sign +1 the drop onto an edge (the highest contact),
    -1 the lowest tool surface over a moving tip's line."""
    mm = sign * m
    if kind == 0:
        return mm * h / math.sqrt(1.0 + mm * mm)
    if kind == 1:
        if mm > 0:
            return h
        if mm < 0:
            return -h
        return 0.0
    if abs(mm) < slope:
        return mm * d0 / math.sqrt(slope * slope - mm * mm)
    return h if mm > 0 else -h


@njit(cache=True)
def _edge(kind, rad, slope, px, pv, ax, av, az, bx, bv, bz):
    """The highest tip touching the segment a-b (-inf when it is not under the tool)."""
    ux = bx - ax
    uv = bv - av
    length = math.sqrt(ux * ux + uv * uv)
    if length == 0.0:
        return -np.inf
    ux /= length
    uv /= length
    qx = px - ax
    qv = pv - av
    s0 = qx * ux + qv * uv
    d0 = abs(qx * uv - qv * ux)
    if d0 > rad:
        return -np.inf
    h = math.sqrt(max(rad * rad - d0 * d0, 0.0))
    lo = max(0.0, s0 - h)
    hi = min(length, s0 + h)
    if lo > hi:
        return -np.inf
    m = (bz - az) / length
    s = s0 + _line_best(kind, rad, slope, m, d0, h, 1.0)
    s = min(max(s, lo), hi)
    t = s - s0
    return az + m * s - _profile(kind, rad, slope, math.sqrt(d0 * d0 + t * t))


@njit(cache=True)
def _vertex(kind, rad, slope, px, pv, x, v, z):
    d2 = (x - px) ** 2 + (v - pv) ** 2
    if d2 > rad * rad:
        return -np.inf
    return z - _profile(kind, rad, slope, math.sqrt(d2))


@njit(cache=True)
def _facet(kind, rad, slope, px, pv, ax, av, az, bx, bv, bz, cx, cv, cz):
    """The tip touching the triangle's inside (-inf when the contact lies outside it)."""
    e1x, e1v, e1z = bx - ax, bv - av, bz - az
    e2x, e2v, e2z = cx - ax, cv - av, cz - az
    det = e1x * e2v - e2x * e1v  # twice the signed area seen from above
    if det == 0.0:
        return -np.inf
    # z = az + ga (x - ax) + gb (v - av)
    ga = (e1z * e2v - e2z * e1v) / det
    gb = (e1x * e2z - e2x * e1z) / det
    g = math.sqrt(ga * ga + gb * gb)
    if kind == 0:
        c = rad / math.sqrt(1.0 + g * g)
        qx, qv = px + ga * c, pv + gb * c
    elif (kind == 1 and g > 0.0) or (kind == 2 and g > slope):
        qx, qv = px + rad * ga / g, pv + rad * gb / g
    else:
        qx, qv = px, pv
    rx, rv = qx - ax, qv - av
    l1 = (rx * e2v - e2x * rv) / det
    l2 = (e1x * rv - rx * e1v) / det
    eps = -1e-12
    if l1 < eps or l2 < eps or 1.0 - l1 - l2 < eps:
        return -np.inf
    r = math.sqrt((qx - px) ** 2 + (qv - pv) ** 2)
    return az + ga * rx + gb * rv - _profile(kind, rad, slope, r)


@njit(cache=True)
def _cell(xs, vs, z, i, j, kind, rad, slope, px, pv):
    """The highest tip touching cell (i, j): its corners, sides, diagonal and two facets."""
    x0, x1 = xs[j], xs[j + 1]
    v0, v1 = vs[i], vs[i + 1]
    ztl, ztr, zbl, zbr = z[i, j], z[i, j + 1], z[i + 1, j], z[i + 1, j + 1]
    best = _vertex(kind, rad, slope, px, pv, x0, v0, ztl)
    best = max(best, _vertex(kind, rad, slope, px, pv, x1, v0, ztr))
    best = max(best, _vertex(kind, rad, slope, px, pv, x0, v1, zbl))
    best = max(best, _vertex(kind, rad, slope, px, pv, x1, v1, zbr))
    best = max(best, _edge(kind, rad, slope, px, pv, x0, v0, ztl, x1, v0, ztr))
    best = max(best, _edge(kind, rad, slope, px, pv, x0, v1, zbl, x1, v1, zbr))
    best = max(best, _edge(kind, rad, slope, px, pv, x0, v0, ztl, x0, v1, zbl))
    best = max(best, _edge(kind, rad, slope, px, pv, x1, v0, ztr, x1, v1, zbr))
    best = max(best, _edge(kind, rad, slope, px, pv, x0, v1, zbl, x1, v0, ztr))
    # (bottom-left, bottom-right, top-right) and (bottom-left, top-right, top-left)
    best = max(best, _facet(kind, rad, slope, px, pv, x0, v1, zbl, x1, v1, zbr, x1, v0, ztr))
    best = max(best, _facet(kind, rad, slope, px, pv, x0, v1, zbl, x1, v0, ztr, x0, v0, ztl))
    return best


@njit(cache=True)
def _index(coord, spacing, n):
    """The cell (0..n) holding a coordinate: cell k spans the vertices k and k + 1."""
    k = int(math.floor(coord / spacing + 0.5))
    return min(max(k, 0), n)


@njit(cache=True)
def _gap(c, lo, hi):
    """Distance from c to the interval [lo, hi]."""
    if c < lo:
        return lo - c
    if c > hi:
        return c - hi
    return 0.0


@njit(cache=True)
def _clamped_cell(xs, vs, z, cellmax, i, j, kind, rad, slope, px, pv):
    """:func:`_cell` no higher than the cell's bound (its highest corner less the profile at
    its nearest point), so that a cell skipped by its bound could not have raised the best
    even by a rounding: the best is then the same whatever order the cells come in."""
    cx = _gap(px, xs[j], xs[j + 1])
    cv = _gap(pv, vs[i], vs[i + 1])
    e2 = cx * cx + cv * cv
    if e2 > rad * rad:
        return -np.inf
    return min(_cell(xs, vs, z, i, j, kind, rad, slope, px, pv),
               cellmax[i, j] - _profile(kind, rad, slope, math.sqrt(e2)))


@njit(cache=True)
def _drop_one(xs, vs, z, cellmax, blockmax, nb, spacing, kind, rad, slope, px, pv, si, sj):
    """(height, i, j): the tool's tip dropped at (px, pv) and the cell it rests on (-1, -1
    when none lies under it); cell (si, sj) is tried first (a neighbour's contact)."""
    ni = cellmax.shape[0] - 1
    nj = cellmax.shape[1] - 1
    if px + rad < xs[0] or px - rad > xs[-1] or pv + rad < vs[0] or pv - rad > vs[-1]:
        return -np.inf, -1, -1
    i0, i1 = _index(pv - rad, spacing, ni), _index(pv + rad, spacing, ni)
    j0, j1 = _index(px - rad, spacing, nj), _index(px + rad, spacing, nj)
    best, bi_, bj_ = -np.inf, -1, -1
    if si >= 0:
        best = _clamped_cell(xs, vs, z, cellmax, si, sj, kind, rad, slope, px, pv)
        bi_, bj_ = si, sj
    # then the cell under the tip, and the one under its facet's contact point
    ic, jc = _index(pv, spacing, ni), _index(px, spacing, nj)
    if vs[ic] <= pv <= vs[ic + 1] and xs[jc] <= px <= xs[jc + 1]:
        got = _clamped_cell(xs, vs, z, cellmax, ic, jc, kind, rad, slope, px, pv)
        if got > best:
            best, bi_, bj_ = got, ic, jc
        x0, x1, v0, v1 = xs[jc], xs[jc + 1], vs[ic], vs[ic + 1]
        ga = 0.5 * ((z[ic, jc + 1] - z[ic, jc]) + (z[ic + 1, jc + 1] - z[ic + 1, jc])) / (x1 - x0)
        gb = 0.5 * ((z[ic + 1, jc] - z[ic, jc]) + (z[ic + 1, jc + 1] - z[ic, jc + 1])) / (v1 - v0)
        g = math.sqrt(ga * ga + gb * gb)
        if g > 0.0:
            c = rad / math.sqrt(1.0 + g * g) if kind == 0 else rad / g
            ik, jk = _index(pv + gb * c, spacing, ni), _index(px + ga * c, spacing, nj)
            if ik != ic or jk != jc:
                got = _clamped_cell(xs, vs, z, cellmax, ik, jk, kind, rad, slope, px, pv)
                if got > best:
                    best, bi_, bj_ = got, ik, jk
    r2 = rad * rad
    for bi in range(i0 // nb, i1 // nb + 1):
        ia, ib = bi * nb, min(bi * nb + nb, ni + 1)
        dv = _gap(pv, vs[ia], vs[ib])
        for bj in range(j0 // nb, j1 // nb + 1):
            ja, jb = bj * nb, min(bj * nb + nb, nj + 1)
            dx = _gap(px, xs[ja], xs[jb])
            d2 = dx * dx + dv * dv
            if d2 > r2 or blockmax[bi, bj] - _profile(kind, rad, slope, math.sqrt(d2)) <= best:
                continue
            for i in range(max(ia, i0), min(ib, i1 + 1)):
                cv = _gap(pv, vs[i], vs[i + 1])
                for j in range(max(ja, j0), min(jb, j1 + 1)):
                    cx = _gap(px, xs[j], xs[j + 1])
                    e2 = cx * cx + cv * cv
                    if e2 > r2:
                        continue
                    bound = cellmax[i, j] - _profile(kind, rad, slope, math.sqrt(e2))
                    if bound <= best:
                        continue
                    got = min(_cell(xs, vs, z, i, j, kind, rad, slope, px, pv), bound)
                    if got > best:
                        best, bi_, bj_ = got, i, j
    return best, bi_, bj_


@njit(cache=True, parallel=True)
def _drop(xs, vs, z, cellmax, blockmax, nb, spacing, kind, rad, slope, px, pv, out):
    """Every point, in runs of :data:`RUN` consecutive points (one run a thread at a time):
    each point first tries the cell its predecessor rests on, so that the best height is
    close from the start when points follow a line (the result does not depend on it)."""
    n = px.shape[0]
    runs = (n + RUN - 1) // RUN
    for r in prange(runs):
        si, sj = -1, -1
        for k in range(r * RUN, min(r * RUN + RUN, n)):
            out[k], si, sj = _drop_one(xs, vs, z, cellmax, blockmax, nb, spacing, kind, rad,
                                       slope, px[k], pv[k], si, sj)


@njit(cache=True)
def _move(ax, av, az, bx, bv, bz):
    """A move's terms in the plane: unit direction (ux, uv), length, rise per mm m and
    m / sqrt(1 + m^2) (the ball's closest point, :func:`_lowest`)."""
    ux, uv = bx - ax, bv - av
    length = math.sqrt(ux * ux + uv * uv)
    if length == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    m = (bz - az) / length
    return ux / length, uv / length, length, m, m / math.sqrt(1.0 + m * m)


@njit(cache=True, inline="always")
def _lowest(kind, rad, slope, ux, uv, length, m, cm, az, bz, dx, dv):
    """(height, fraction): the lowest the tool's surface passes over the point ``a + (dx,
    dv)`` while its tip moves from a (height az) to b (bz) (+inf when the point never lies
    under it), and where along the move; the move's terms are :func:`_move`'s."""
    if length == 0.0:
        d = math.sqrt(dx * dx + dv * dv)
        if d > rad:
            return np.inf, 0.0
        return min(az, bz) + _profile(kind, rad, slope, d), 0.0 if az <= bz else 1.0
    s0 = dx * ux + dv * uv
    d0 = abs(dx * uv - dv * ux)
    if d0 > rad:
        return np.inf, 0.0
    hh = math.sqrt(max(rad * rad - d0 * d0, 0.0))
    lo = max(0.0, s0 - hh)
    hi = min(length, s0 + hh)
    if lo > hi:
        return np.inf, 0.0
    if kind == 0:  # the ball: its surface over the point is rad - sqrt(hh^2 - t^2) above the tip
        s = min(max(s0 - cm * hh, lo), hi)
        t = s - s0
        return az + m * s + rad - math.sqrt(max(hh * hh - t * t, 0.0)), s / length
    s = min(max(s0 + _line_best(kind, rad, slope, m, d0, hh, -1.0), lo), hi)
    t = s - s0
    return az + m * s + _profile(kind, rad, slope, math.sqrt(d0 * d0 + t * t)), s / length


@njit(cache=True, inline="always")
def _row_span(ux, uv, length, rad, dv):
    """The offsets dx (from the move's start) at which a point ``dv`` across from it can lie
    under the tool somewhere along the move: ``(lo, hi)``, empty when lo > hi."""
    if length == 0.0:
        if abs(dv) > rad:
            return 1.0, 0.0
        w = math.sqrt(rad * rad - dv * dv)
        return -w, w
    lo, hi = -np.inf, np.inf
    if uv != 0.0:  # within rad of the move's line
        p, q = (dv * ux - rad) / uv, (dv * ux + rad) / uv
        lo, hi = max(lo, min(p, q)), min(hi, max(p, q))
    elif abs(dv * ux) > rad:
        return 1.0, 0.0
    if ux != 0.0:  # within rad of its ends, along it
        p, q = (-rad - dv * uv) / ux, (length + rad - dv * uv) / ux
        lo, hi = max(lo, min(p, q)), min(hi, max(p, q))
    elif not -rad <= dv * uv <= length + rad:
        return 1.0, 0.0
    return lo, hi


@njit(cache=True)
def _block_floor(kind, rad, slope, ux, uv, length, m, az, bz, x0, x1, v0, v1):
    """A lower bound of the tool's surface over the rectangle [x0, x1] x [v0, v1] (offsets
    from the move's start) along the move: the lowest tip within reach of it plus the
    profile at its nearest distance across; +inf when the tool never reaches it."""
    if length == 0.0:
        ex = max(x0, min(0.0, x1))
        ev = max(v0, min(0.0, v1))
        d = math.sqrt(ex * ex + ev * ev)
        return np.inf if d > rad else min(az, bz) + _profile(kind, rad, slope, d)
    smin, smax, emin, emax = np.inf, -np.inf, np.inf, -np.inf
    for dx in (x0, x1):
        for dv in (v0, v1):
            s = dx * ux + dv * uv
            e = dx * uv - dv * ux
            smin, smax = min(smin, s), max(smax, s)
            emin, emax = min(emin, e), max(emax, e)
    d = 0.0 if emin <= 0.0 <= emax else min(abs(emin), abs(emax))
    lo, hi = max(0.0, smin - rad), min(length, smax + rad)
    if d > rad or lo > hi:
        return np.inf
    return min(az + m * lo, az + m * hi) + _profile(kind, rad, slope, d)


@njit(cache=True, parallel=True)
def _clearance(xs, vs, z, zblock, nb, spacing, a, b, kind, rad, slope, threshold, excess,
               where):
    """Per segment the largest z[i, j] less the lowest tool surface over vertex (i, j), by
    blocks of nb x nb vertices (``zblock`` their highest): a block, or a vertex, that cannot
    beat the deepest found or ``threshold`` is skipped."""
    top = vs[-1]
    ni, nj = z.shape
    for n in prange(a.shape[0]):
        ax, av, az = a[n, 0], top - a[n, 1], a[n, 2]
        bx, bv, bz = b[n, 0], top - b[n, 1], b[n, 2]
        ux, uv, length, m, cm = _move(ax, av, az, bx, bv, bz)
        j0 = _index(min(ax, bx) - rad, spacing, nj - 1)
        j1 = min(_index(max(ax, bx) + rad, spacing, nj - 1) + 1, nj - 1)
        i0 = _index(min(av, bv) - rad, spacing, ni - 1)
        i1 = min(_index(max(av, bv) + rad, spacing, ni - 1) + 1, ni - 1)
        worst, at = -np.inf, 0.0
        for bi in range(i0 // nb, i1 // nb + 1):
            ia, ib = max(bi * nb, i0), min(bi * nb + nb - 1, i1)
            for bj in range(j0 // nb, j1 // nb + 1):
                ja, jb = max(bj * nb, j0), min(bj * nb + nb - 1, j1)
                low = _block_floor(kind, rad, slope, ux, uv, length, m, az, bz, xs[ja] - ax,
                                   xs[jb] - ax, vs[ia] - av, vs[ib] - av)
                limit = max(worst, threshold)
                if zblock[bi, bj] - low <= limit:
                    continue
                for i in range(ia, ib + 1):
                    dv = vs[i] - av
                    for j in range(ja, jb + 1):
                        if z[i, j] - low <= limit:
                            continue
                        h, t = _lowest(kind, rad, slope, ux, uv, length, m, cm, az, bz,
                                       xs[j] - ax, dv)
                        if z[i, j] - h > limit:
                            worst, at = z[i, j] - h, t
                            limit = max(worst, threshold)
        excess[n] = worst
        where[n] = at


@njit(cache=True)
def _sweep_one(a, b, spacing, kind, rad, slope, r0, r1, out):
    """Lower ``out`` (rows r0..r1-1) by the tool's surface moving from a to b."""
    h, w = out.shape
    top = h * spacing
    ax, av, az = a[0], top - a[1], a[2]
    bx, bv, bz = b[0], top - b[1], b[2]
    ux, uv, length, m, cm = _move(ax, av, az, bx, bv, bz)
    ra = max(int(math.floor((min(av, bv) - rad) / spacing - 0.5)), r0)
    rb = min(int(math.ceil((max(av, bv) + rad) / spacing - 0.5)), r1 - 1)
    floor = min(az, bz)  # the tool's surface is nowhere lower than its lower end's tip
    for r in range(ra, rb + 1):
        dv = (r + 0.5) * spacing - av
        lo, hi = _row_span(ux, uv, length, rad, dv)
        if lo > hi:
            continue
        c0 = max(int(math.floor((ax + lo) / spacing - 0.5)), 0)
        c1 = min(int(math.ceil((ax + hi) / spacing - 0.5)), w - 1)
        # along a row a move along it stays |dv| away: its surface is the profile higher
        low_row = floor + _profile(kind, rad, slope, abs(dv)) if uv == 0.0 else floor
        for c in range(c0, c1 + 1):
            if out[r, c] <= low_row:
                continue
            low, _ = _lowest(kind, rad, slope, ux, uv, length, m, cm, az, bz,
                             (c + 0.5) * spacing - ax, dv)
            if low < out[r, c]:
                out[r, c] = low


@njit(cache=True, parallel=True)
def _sweep(a, b, spacing, kind, rad, slope, out):
    """Every segment over bands of rows, one band a thread (each band sees every segment in
    the same order, so the result does not depend on the bands)."""
    h = out.shape[0]
    nb = max(min(h, 8), 1)
    for k in prange(nb):
        r0 = (k * h) // nb
        r1 = ((k + 1) * h) // nb
        for n in range(a.shape[0]):
            _sweep_one(a[n], b[n], spacing, kind, rad, slope, r0, r1, out)
