"""The top raster: a solid's upward-facing surface sampled on a pixel grid."""

from __future__ import annotations

import numpy as np

from graph.types import Mesh

from ..jit import njit, prange, threads


@njit(cache=True, parallel=True)
def _raster_top(verts, faces, x0, y0, spacing, h, w, out, ids, nb, clo, chi):
    """numba kernel of :func:`raster_top`: ``nb`` bands of rows in parallel, each meeting every
    triangle in order (so each grid point sees the triangles in the same order whatever
    ``nb``); row r only at the columns ``clo[r]..chi[r]``."""
    for b in prange(nb):
        _raster_band(verts, faces, x0, y0, spacing, (b * h) // nb, ((b + 1) * h) // nb - 1, w,
                     out, ids, clo, chi)


@njit(cache=True)
def _raster_band(verts, faces, x0, y0, spacing, rlo, rhi, w, out, ids, clo, chi):
    """:func:`_raster_top` over the rows ``rlo..rhi``."""
    for f in range(faces.shape[0]):
        ax, ay, az = verts[faces[f, 0], 0], verts[faces[f, 0], 1], verts[faces[f, 0], 2]
        bx, by, bz = verts[faces[f, 1], 0], verts[faces[f, 1], 1], verts[faces[f, 1], 2]
        cx, cy, cz = verts[faces[f, 2], 0], verts[faces[f, 2], 1], verts[faces[f, 2], 2]
        det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        if det <= 1e-12 * spacing * spacing:
            continue  # walls, bottom and degenerate triangles
        cmin = int(np.ceil((min(ax, bx, cx) - x0) / spacing - 1e-9))
        cmax = int(np.floor((max(ax, bx, cx) - x0) / spacing + 1e-9))
        # row r has y = y0 - r * spacing
        rmin = int(np.ceil((y0 - max(ay, by, cy)) / spacing - 1e-9))
        rmax = int(np.floor((y0 - min(ay, by, cy)) / spacing + 1e-9))
        cmin, rmin = max(cmin, 0), max(rmin, rlo)
        cmax, rmax = min(cmax, w - 1), min(rmax, rhi)
        if rmin > rmax or cmin > cmax:
            continue
        tol = -1e-9 * det
        for r in range(rmin, rmax + 1):
            py = y0 - r * spacing
            for c in range(max(cmin, clo[r]), min(cmax, chi[r]) + 1):
                px = x0 + c * spacing
                l1 = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay))
                l2 = ((bx - ax) * (py - ay) - (px - ax) * (by - ay))
                if l1 < tol or l2 < tol or det - l1 - l2 < tol:
                    continue
                zz = az + (l1 * (bz - az) + l2 * (cz - az)) / det
                if zz > out[r, c]:
                    out[r, c] = zz
                    ids[r, c] = f


@njit(cache=True, parallel=True)
def _hit_normals(verts, faces, cn, fid, hit, xs, ys, out):
    """numba kernel of :func:`hit_normals`."""
    h, w = fid.shape
    for r in prange(h):
        py = ys[r]
        for c in range(w):
            if not hit[r, c]:
                out[r, c, 0] = out[r, c, 1] = out[r, c, 2] = 0.0
                continue
            f = fid[r, c]
            ax, ay = verts[faces[f, 0], 0], verts[faces[f, 0], 1]
            bx, by = verts[faces[f, 1], 0], verts[faces[f, 1], 1]
            cx, cy = verts[faces[f, 2], 0], verts[faces[f, 2], 1]
            px = xs[c]
            det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
            if det == 0:
                det = 1.0
            l1 = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay)) / det
            l2 = ((bx - ax) * (py - ay) - (px - ax) * (by - ay)) / det
            l0 = 1.0 - l1 - l2
            n0 = l0 * cn[f, 0, 0] + l1 * cn[f, 1, 0] + l2 * cn[f, 2, 0]
            n1 = l0 * cn[f, 0, 1] + l1 * cn[f, 1, 1] + l2 * cn[f, 2, 1]
            n2 = l0 * cn[f, 0, 2] + l1 * cn[f, 1, 2] + l2 * cn[f, 2, 2]
            length = max(np.sqrt(n0 * n0 + n1 * n1 + n2 * n2), 1e-12)
            out[r, c, 0] = n0 / length
            out[r, c, 1] = n1 / length
            out[r, c, 2] = n2 / length


def raster_top(verts: np.ndarray, faces: np.ndarray, x0: float, y0: float, spacing: float,
               h: int, w: int, out: np.ndarray, ids: np.ndarray | None = None,
               rows: np.ndarray | None = None) -> None:
    """Raise ``out`` (h x w, float64) to the highest upward-facing triangle over each grid point.

    Grid point (row r, column c) lies at ``(x0 + c spacing, y0 - r spacing)``; a triangle counts
    when it is counter-clockwise seen from above (walls, bottoms and degenerate triangles do
    not). ``verts`` (float64) and ``faces`` (int64) must be C-contiguous. ``ids`` (h x w
    int64), if given, receives the index of the triangle that set each value. ``rows`` (h x w
    bool), if given, limits each row to the columns from its first to its last set point (the
    others keep their values; a row with none set is skipped).
    """
    if ids is None:
        ids = np.empty((h, w), np.int64)
    clo, chi = np.zeros(h, np.int64), np.full(h, w - 1, np.int64)
    if rows is not None:
        rows = np.asarray(rows, bool)
        some = rows.any(1)
        clo = np.where(some, np.argmax(rows, 1), w)
        chi = np.where(some, w - 1 - np.argmax(rows[:, ::-1], 1), -1)
    _raster_top(verts, faces, x0, y0, spacing, h, w, out, ids, min(threads(), max(h, 1)), clo,
                chi)


def hit_normals(verts: np.ndarray, faces: np.ndarray, corner: np.ndarray, ids: np.ndarray,
                hit: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Unit smooth normals (h x w x 3) at the grid points ``(xs[c], ys[r])``: the barycentric
    mix (in x, y) of the corner normals ``corner`` (F x 3 x 3) of triangle ``ids[r, c]`` where
    ``hit``, zero elsewhere."""
    out = np.empty(ids.shape + (3,))
    _hit_normals(np.ascontiguousarray(verts, np.float64), np.ascontiguousarray(faces, np.int64),
                 np.ascontiguousarray(corner, np.float64), np.ascontiguousarray(ids, np.int64),
                 np.ascontiguousarray(hit), np.ascontiguousarray(xs, np.float64),
                 np.ascontiguousarray(ys, np.float64), out)
    return out


def top_surface(mesh: Mesh, shape: tuple[int, int], width_mm: float) -> np.ndarray:
    """Height (mm) of a solid's upward-facing surface sampled at the pixel centres.

    The highest upward-facing triangle over each pixel centre of an H x W picture laid out as in
    :func:`nodes.mesh.solid.build_solid`; NaN where no such triangle covers the centre.
    """
    h, w = shape
    spacing = width_mm / w
    out = np.full((h, w), -np.inf)
    raster_top(np.ascontiguousarray(mesh.vertices, dtype=np.float64),
               np.ascontiguousarray(mesh.faces, dtype=np.int64),
               0.5 * spacing, (h - 0.5) * spacing, spacing, h, w, out)
    out[~np.isfinite(out)] = np.nan
    return out
