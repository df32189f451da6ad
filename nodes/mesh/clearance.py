"""Clearance above a set of triangles, on a grid of square cells in the (x, y) plane.

:meth:`Grid.envelope` raises each cell to an upper bound of the height of every triangle whose
(x, y) footprint meets the cell; :meth:`Grid.clear_above` tells which triangles of another set
lie strictly above that bound over every cell they meet, and so above every point of the first
set in the vertical prism over them. Both are conservative: a triangle meets the cells of each
row that its x range within the row's band reaches (both widened by a millionth of a cell),
and its height over a cell is bounded by its highest corner and by its plane's largest value
over the part of the cell in that range.
"""

from __future__ import annotations

import numpy as np

from ..jit import njit, prange, threads


@njit(cache=True)
def _span(ax, ay, bx, by, cx, cy, ya, yb):
    """The x range of triangle abc within the band ya <= y <= yb (empty: lo > hi)."""
    lo, hi = np.inf, -np.inf
    for k in range(3):
        if k == 0:
            px, py, qx, qy = ax, ay, bx, by
        elif k == 1:
            px, py, qx, qy = bx, by, cx, cy
        else:
            px, py, qx, qy = cx, cy, ax, ay
        if py == qy:
            if ya <= py <= yb:
                lo, hi = min(lo, px, qx), max(hi, px, qx)
            continue
        t0, t1 = (ya - py) / (qy - py), (yb - py) / (qy - py)
        if t0 > t1:
            t0, t1 = t1, t0
        t0, t1 = max(t0, 0.0), min(t1, 1.0)
        if t0 <= t1:
            x0, x1 = px + t0 * (qx - px), px + t1 * (qx - px)
            lo, hi = min(lo, x0, x1), max(hi, x0, x1)
    return lo, hi


@njit(cache=True, parallel=True)
def _envelope(verts, faces, x0, y0, cs, env, nb):
    """Kernel of :meth:`Grid.envelope`: ``nb`` bands of rows in parallel, each meeting every
    triangle (a cell keeps the largest bound: the order never matters)."""
    eh = env.shape[0]
    for b in prange(nb):
        _envelope_band(verts, faces, x0, y0, cs, env, (b * eh) // nb, ((b + 1) * eh) // nb - 1)


@njit(cache=True)
def _envelope_band(verts, faces, x0, y0, cs, env, rlo, rhi):
    """:func:`_envelope` over the rows ``rlo..rhi``."""
    eh, ew = env.shape
    pad = 1e-6 * cs
    for f in range(faces.shape[0]):
        i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = verts[i, 0], verts[i, 1], verts[i, 2]
        bx, by, bz = verts[j, 0], verts[j, 1], verts[j, 2]
        cx, cy, cz = verts[k, 0], verts[k, 1], verts[k, 2]
        r0 = max(int(np.floor((min(ay, by, cy) - pad - y0) / cs)), rlo)
        r1 = min(int(np.floor((max(ay, by, cy) + pad - y0) / cs)), rhi)
        if r0 > r1 or max(ax, bx, cx) < x0 or min(ax, bx, cx) > x0 + ew * cs:
            continue
        zmax = max(az, bz, cz)
        det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        span = max(max(ax, bx, cx) - min(ax, bx, cx), max(ay, by, cy) - min(ay, by, cy))
        plane = abs(det) > 1e-9 * span * span
        gx = gy = 0.0
        if plane:
            gx = ((bz - az) * (cy - ay) - (cz - az) * (by - ay)) / det
            gy = ((cz - az) * (bx - ax) - (bz - az) * (cx - ax)) / det
        for r in range(r0, r1 + 1):
            ya, yb = y0 + r * cs - pad, y0 + (r + 1) * cs + pad
            lo, hi = _span(ax, ay, bx, by, cx, cy, ya, yb)
            if lo > hi:
                continue
            lo, hi = lo - pad, hi + pad
            c0 = max(int(np.floor((lo - x0) / cs)), 0)
            c1 = min(int(np.floor((hi - x0) / cs)), ew - 1)
            for c in range(c0, c1 + 1):
                v = zmax
                if plane:  # the plane's largest value over the part of the cell in range
                    xa, xb = max(x0 + c * cs, lo), min(x0 + (c + 1) * cs, hi)
                    v = min(v, az + max(gx * (xa - ax), gx * (xb - ax))
                            + max(gy * (ya - ay), gy * (yb - ay)))
                if v > env[r, c]:
                    env[r, c] = v


@njit(cache=True, parallel=True)
def _clear_above(verts, faces, x0, y0, cs, env, margin, out):
    eh, ew = env.shape
    pad = 1e-6 * cs
    for f in prange(faces.shape[0]):
        i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = verts[i, 0], verts[i, 1], verts[i, 2]
        bx, by, bz = verts[j, 0], verts[j, 1], verts[j, 2]
        cx, cy, cz = verts[k, 0], verts[k, 1], verts[k, 2]
        out[f] = False
        if (bx - ax) * (cy - ay) - (cx - ax) * (by - ay) <= 0.0:
            continue  # seen from below or on edge: not a clear part of an upward sheet
        r0 = int(np.floor((min(ay, by, cy) - pad - y0) / cs))
        r1 = int(np.floor((max(ay, by, cy) + pad - y0) / cs))
        c0 = int(np.floor((min(ax, bx, cx) - pad - x0) / cs))
        c1 = int(np.floor((max(ax, bx, cx) + pad - x0) / cs))
        if r0 < 0 or r1 >= eh or c0 < 0 or c1 >= ew:
            continue  # beyond the grid: unknown
        low = min(az, bz, cz) - margin
        ok = True
        for r in range(r0, r1 + 1):  # first the whole box around the triangle
            for c in range(c0, c1 + 1):
                if env[r, c] >= low:
                    ok = False
        if ok:
            out[f] = True
            continue
        ok = True
        for r in range(r0, r1 + 1):
            ya, yb = y0 + r * cs - pad, y0 + (r + 1) * cs + pad
            lo, hi = _span(ax, ay, bx, by, cx, cy, ya, yb)
            if lo > hi:
                continue
            c0 = int(np.floor((lo - pad - x0) / cs))
            c1 = int(np.floor((hi + pad - x0) / cs))
            if c0 < 0 or c1 >= ew:
                ok = False
                break
            for c in range(c0, c1 + 1):
                if env[r, c] >= low:
                    ok = False
                    break
            if not ok:
                break
        out[f] = ok


@njit(cache=True)
def _extent(points, lo, hi):
    lo[0], lo[1], hi[0], hi[1] = np.inf, np.inf, -np.inf, -np.inf
    for i in range(points.shape[0]):
        for d in range(2):
            lo[d] = min(lo[d], points[i, d])
            hi[d] = max(hi[d], points[i, d])


class Grid:
    """Cells of side ``cs`` mm covering ``[x0, x0 + w cs] x [y0, y0 + h cs]`` (row r, column c:
    the cell ``[x0 + c cs, x0 + (c + 1) cs] x [y0 + r cs, y0 + (r + 1) cs]``), each holding
    the bound so far (-inf: nothing)."""

    @classmethod
    def over(cls, points: np.ndarray, cs: float, most: int = 4096) -> "Grid":
        """A grid covering the (x, y) extent of ``points`` (n x 3), its cells of side ``cs``,
        or larger where that would take more than ``most`` cells along a side (the bounds
        stay conservative, and the memory bounded)."""
        lo, hi = np.empty(2), np.empty(2)
        _extent(np.ascontiguousarray(points, np.float64), lo, hi)
        return cls(lo, hi, max(float(cs), float(np.max(hi - lo)) / most))

    def __init__(self, lo, hi, cs: float):
        self.cs = float(cs)
        self.x0, self.y0 = float(lo[0]) - cs, float(lo[1]) - cs
        w = int(np.ceil((float(hi[0]) - self.x0) / cs)) + 2
        h = int(np.ceil((float(hi[1]) - self.y0) / cs)) + 2
        self.env = np.full((h, w), -np.inf)

    def envelope(self, verts: np.ndarray, faces: np.ndarray) -> None:
        """Raise the cells to the height of the triangles ``faces`` of ``verts`` (x, y, z)."""
        _envelope(np.ascontiguousarray(verts, np.float64), np.ascontiguousarray(faces, np.int64),
                  self.x0, self.y0, self.cs, self.env, min(threads(), self.env.shape[0]))

    def clear_above(self, verts: np.ndarray, faces: np.ndarray, margin: float) -> np.ndarray:
        """Per triangle: counter-clockwise seen from above, inside the grid, and every corner
        more than ``margin`` above the bound of every cell its footprint meets."""
        out = np.empty(len(faces), np.bool_)
        _clear_above(np.ascontiguousarray(verts, np.float64),
                     np.ascontiguousarray(faces, np.int64), self.x0, self.y0, self.cs,
                     self.env, float(margin), out)
        return out
