"""The top surface of a padded sample grid, cut along an outline (marching squares).

A relief's top is a height field sampled on a padded grid: the pixel centres plus a ring of
points on the picture's edge (:func:`grid_coords`). The part of the grid inside the solid is cut
out through the grid edges that leave it, midway or where a signed distance crosses zero
(:func:`cut_grid`). Each cell is whole, cut or outside by the marching-squares case of its
corners (:func:`cell_cases`): whole cells get two triangles each, or an adaptive triangulation
away from the cut (:func:`whole_cells`); cut cells get the triangles of their case and the cut's
wall segments (:func:`cut_cells`). :func:`grid_top` runs these steps and gives the top's
directed outline too. The plate and cut solids (:mod:`nodes.mesh.solid`), the forms
(:mod:`nodes.mesh.forms`) and the wrapped reliefs (:mod:`nodes.mesh.wrap`) are built on it; the
layout in millimetres is described in :mod:`nodes.mesh`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..jit import njit
from .rtin import rtin_triangles
from .topology import boundary_edges


# Local point ids of a grid cell: corners 0..3 counter-clockwise seen from above starting at the
# bottom-left, then the midpoints of the edges 0-1 (4), 1-2 (5), 2-3 (6), 3-0 (7).
_WALK = (0, 4, 1, 5, 2, 6, 3, 7)


def _case_tables():
    """Triangles and cut (wall) segments of each of the 16 marching-squares cases."""
    tris, walls = [], []
    for case in range(16):
        inside = [(case >> k) & 1 for k in range(4)]
        if case in (5, 10):  # saddle: the two inside corners stay apart
            polys = [[k, 4 + k, 4 + (k + 3) % 4] for k in range(4) if inside[k]]
        else:
            poly = []
            for p in _WALK:
                if p < 4:
                    if inside[p]:
                        poly.append(p)
                elif inside[p - 4] != inside[(p - 3) % 4]:
                    poly.append(p)
            polys = [poly] if poly else []
        t, w = [], []
        for poly in polys:
            t += [(poly[0], poly[k], poly[k + 1]) for k in range(1, len(poly) - 1)]
            w += [(a, b) for a, b in zip(poly, poly[1:] + poly[:1]) if a >= 4 and b >= 4]
        tris.append(np.array(t, dtype=np.int64).reshape(-1, 3))
        walls.append(np.array(w, dtype=np.int64).reshape(-1, 2))
    return tris, walls


_CASE_TRIS, _CASE_WALLS = _case_tables()


def grid_coords(h: int, w: int, spacing: float):
    """x of the padded columns and y of the padded rows, in mm.

    The pixel centres of an ``h`` x ``w`` picture whose pixels are ``spacing`` mm apart, row 0 at
    the top, plus the ring on the picture's edge: ``(xs, ys)`` of ``w + 2`` and ``h + 2`` values.
    """
    xs = np.concatenate([[0.0], (np.arange(w) + 0.5), [float(w)]]) * spacing
    ys = np.concatenate([[float(h)], (h - np.arange(h) - 0.5), [0.0]]) * spacing
    return xs, ys


def _border_pairs(hp: int, wp: int):
    """The padded grid's outer edges in counter-clockwise order (seen from above).

    Returns (p, q) flat vertex indices and (kind, index) of the edge's midpoint: kind 0 = a
    horizontal edge (flat index into the hp x (wp-1) array), 1 = a vertical edge ((hp-1) x wp).
    """
    j = np.arange(wp - 1)
    i = np.arange(hp - 1)
    last_r, last_c = hp - 1, wp - 1
    # bottom row left to right
    p0 = last_r * wp + j
    q0 = p0 + 1
    m0 = last_r * (wp - 1) + j
    # right column bottom to top
    rr = last_r - i
    p1 = rr * wp + last_c
    q1 = (rr - 1) * wp + last_c
    m1 = (rr - 1) * wp + last_c
    # top row right to left
    cc = last_c - j
    p2 = cc
    q2 = cc - 1
    m2 = cc - 1
    # left column top to bottom
    p3 = i * wp
    q3 = (i + 1) * wp
    m3 = i * wp
    p = np.concatenate([p0, p1, p2, p3])
    q = np.concatenate([q0, q1, q2, q3])
    kind = np.concatenate([np.zeros_like(m0), np.ones_like(m1), np.zeros_like(m2),
                           np.ones_like(m3)])
    m = np.concatenate([m0, m1, m2, m3])
    return p, q, kind, m


@dataclass
class CutGrid:
    """The padded vertex grid of a top surface and its cut points.

    ``gid``: vertex id of each inside grid point (-1 outside); ``hid``/``vid``: id of the cut
    point on each horizontal / vertical grid edge whose ends differ (-1 elsewhere). Ids count
    the inside grid points first, then the horizontal, then the vertical cut points; ``top``
    holds their positions in mm.
    """

    xs: np.ndarray
    ys: np.ndarray
    zp: np.ndarray
    inside: np.ndarray
    gid: np.ndarray
    hcut: np.ndarray
    vcut: np.ndarray
    hid: np.ndarray
    vid: np.ndarray
    n_grid: int
    n_h: int
    n_v: int
    top: np.ndarray = None

    @property
    def n_top(self) -> int:
        return self.n_grid + self.n_h + self.n_v

    def at_cuts(self, values: np.ndarray):
        """Per cut point (horizontal ones, then vertical ones), the value of a padded grid
        array at the edge's inside end."""
        inside = self.inside
        r, c = np.nonzero(self.hcut)
        h = np.where(inside[r, c], values[r, c], values[r, c + 1])
        r, c = np.nonzero(self.vcut)
        v = np.where(inside[r, c], values[r, c], values[r + 1, c])
        return h, v


def cut_grid(zp, inside, xs, ys, sdf=None) -> CutGrid:
    """The padded vertex grid of heights ``zp`` (mm) at ``xs`` x ``ys`` with its cut points.

    The grid points where ``inside`` holds belong to the top; a cut point sits on every grid
    edge leaving the inside: midway, or where the linear interpolation of ``sdf`` (a signed
    distance, <= 0 inside) along the edge is zero, kept at least 1% of the edge from either end.
    """
    hp, wp = zp.shape
    inside = np.ascontiguousarray(inside, np.bool_)
    hcut = inside[:, :-1] != inside[:, 1:]
    vcut = inside[:-1, :] != inside[1:, :]
    n_grid, n_h, n_v = (int(np.count_nonzero(a)) for a in (inside, hcut, vcut))
    gid = np.empty((hp, wp), np.int64)
    hid = np.empty(hcut.shape, np.int64)
    vid = np.empty(vcut.shape, np.int64)
    top = np.empty((n_grid + n_h + n_v, 3))
    has_sdf = sdf is not None
    zp64 = np.ascontiguousarray(zp, np.float64)
    _number_grid(zp64, inside, hcut, vcut, np.asarray(xs, np.float64),
                 np.asarray(ys, np.float64),
                 np.ascontiguousarray(sdf, np.float64) if has_sdf else zp64, has_sdf, gid, hid,
                 vid, top)
    g = CutGrid(xs, ys, zp, inside, gid, hcut, vcut, hid, vid, n_grid, n_h, n_v)
    g.top = top
    return g


@njit(cache=True)
def _number_grid(zp, inside, hcut, vcut, xs, ys, sdf, has_sdf, gid, hid, vid, top):
    """Kernel of :func:`cut_grid`: ids row by row (the inside grid points, then the
    horizontal, then the vertical cut points; -1 elsewhere) and their positions."""
    hp, wp = zp.shape
    k = 0
    for r in range(hp):
        for c in range(wp):
            if inside[r, c]:
                gid[r, c] = k
                top[k, 0], top[k, 1], top[k, 2] = xs[c], ys[r], zp[r, c]
                k += 1
            else:
                gid[r, c] = -1
    for r in range(hp):
        for c in range(wp - 1):
            if not hcut[r, c]:
                hid[r, c] = -1
                continue
            hid[r, c] = k
            if has_sdf:  # where sdf's line crosses zero, 1% of the edge from either end
                t = min(max(sdf[r, c] / (sdf[r, c] - sdf[r, c + 1]), 0.01), 0.99)
                top[k, 0] = xs[c] + t * (xs[c + 1] - xs[c])
            else:
                top[k, 0] = 0.5 * (xs[c] + xs[c + 1])
            top[k, 1] = ys[r]
            top[k, 2] = zp[r, c] if inside[r, c] else zp[r, c + 1]
            k += 1
    for r in range(hp - 1):
        for c in range(wp):
            if not vcut[r, c]:
                vid[r, c] = -1
                continue
            vid[r, c] = k
            top[k, 0] = xs[c]
            if has_sdf:
                t = min(max(sdf[r, c] / (sdf[r, c] - sdf[r + 1, c]), 0.01), 0.99)
                top[k, 1] = ys[r] + t * (ys[r + 1] - ys[r])
            else:
                top[k, 1] = 0.5 * (ys[r] + ys[r + 1])
            top[k, 2] = zp[r, c] if inside[r, c] else zp[r + 1, c]
            k += 1


def cell_cases(inside):
    """Each cell's marching-squares case, and which cells are whole and which are cut.

    Returns ``(case, full, partial)``: per cell of the padded grid ``inside``, its case (bit 0
    the bottom-left corner inside, then counter-clockwise), whether all four corners are inside,
    and whether some but not all are.
    """
    inside = np.ascontiguousarray(inside, np.bool_)
    shape = (inside.shape[0] - 1, inside.shape[1] - 1)
    case = np.empty(shape, np.uint8)
    full, partial = np.empty(shape, np.bool_), np.empty(shape, np.bool_)
    _cases(inside, case, full, partial)
    return case, full, partial


@njit(cache=True, nogil=True)
def _cases(inside, case, full, partial):
    """Kernel of :func:`cell_cases`: bit 0 the cell's bottom-left corner, then
    counter-clockwise (bottom-right, top-right, top-left)."""
    for i in range(case.shape[0]):
        for j in range(case.shape[1]):
            k = (np.uint8(inside[i + 1, j]) | (np.uint8(inside[i + 1, j + 1]) << 1)
                 | (np.uint8(inside[i, j + 1]) << 2) | (np.uint8(inside[i, j]) << 3))
            case[i, j] = k
            full[i, j] = k == 15
            partial[i, j] = k != 0 and k != 15


@njit(cache=True, nogil=True)
def two_per_cell(gid, full, out):
    """Two triangles per cell of ``full``, row by row: (bottom-left, bottom-right, top-right)
    and (bottom-left, top-right, top-left) of the grid's vertex ids ``gid``."""
    k = 0
    for i in range(full.shape[0]):
        for j in range(full.shape[1]):
            if full[i, j]:
                c0, c1, c2, c3 = gid[i + 1, j], gid[i + 1, j + 1], gid[i, j + 1], gid[i, j]
                out[k, 0], out[k, 1], out[k, 2] = c0, c1, c2
                out[k + 1, 0], out[k + 1, 1], out[k + 1, 2] = c0, c2, c3
                k += 2


def whole_cells(g: CutGrid, full, partial, adaptive_mm, nested=False):
    """Triangles of the whole cells: two per cell, or adaptive away from the cut.

    ``adaptive_mm > 0``: a right-triangulated irregular network (:func:`rtin_triangles`,
    ``nested``: its nested bound) within ``adaptive_mm`` of every sample, full resolution next
    to the cut cells, the highest sample kept a vertex. Returns vertex ids of ``g``, (T, 3).
    """
    gid = g.gid
    if adaptive_mm > 0:
        # cells next to the cut stay at full resolution: the cut cells' own triangles meet
        # whole cell edges there
        fine = _dilate(partial)
        # the highest sample stays a vertex: the Z extent remains exactly base + depth
        r, c = np.unravel_index(np.argmax(np.where(g.inside, g.zp, -np.inf)), g.zp.shape)
        fine[max(r - 1, 0):r + 1, max(c - 1, 0):c + 1] = True
        tri = rtin_triangles(g.zp, float(adaptive_mm), cells=full, fine=fine, xs=g.xs, ys=g.ys,
                             nested=nested)
        return gid.ravel()[tri]
    out = np.empty((2 * int(np.count_nonzero(full)), 3), np.int64)
    two_per_cell(gid, full, out)
    return out


def cut_cells(g: CutGrid, case, partial):
    """Triangles of the cut cells from the case tables, and the cut's wall segments.

    Returns ``(cut_faces, walls)``: lists of (T, 3) vertex-id triangles and of (S, 2) directed
    segments along the cut (the inside on their left), one array per case present.
    """
    walls, cut_faces = [], []
    if partial.any():
        gid, hid, vid = g.gid, g.hid, g.vid
        ci, cj = np.nonzero(partial)
        local = np.stack([gid[ci + 1, cj], gid[ci + 1, cj + 1], gid[ci, cj + 1], gid[ci, cj],
                          hid[ci + 1, cj], vid[ci, cj + 1], hid[ci, cj], vid[ci, cj]], 1)
        kcase = case[ci, cj]
        order = np.argsort(kcase, kind="stable")
        local, kcase = local[order], kcase[order]
        for k in range(1, 15):
            sel = kcase == k
            if not sel.any():
                continue
            rows = local[sel]
            cut_faces.append(rows[:, _CASE_TRIS[k]].reshape(-1, 3))
            walls.append(rows[:, _CASE_WALLS[k]].reshape(-1, 2))
    return cut_faces, walls


def _outline(g: CutGrid, top_faces, walls, adaptive):
    """The top surface's directed boundary edges: found from the faces when adaptive, else the
    grid's outer ring where it belongs to the solid, then the cuts."""
    if adaptive:
        return boundary_edges(top_faces, g.n_top)
    hp, wp = g.zp.shape
    p, q, kind, m = _border_pairs(hp, wp)
    fi = g.inside.ravel()
    gflat = g.gid.ravel()
    hid, vid = g.hid, g.vid
    mid = np.where(kind == 0, hid.ravel()[np.minimum(m, hid.size - 1)],
                   vid.ravel()[np.minimum(m, vid.size - 1)])
    pin, qin = fi[p], fi[q]
    a = np.where(pin, gflat[p], mid)
    b = np.where(qin, gflat[q], mid)
    keep = pin | qin
    return np.concatenate([np.stack([a[keep], b[keep]], 1)] + walls)


def _dilate(cells: np.ndarray) -> np.ndarray:
    """A cell map grown by its four edge neighbours.

    That is enough to keep cut cells and the adaptive triangles apart: a cell across an edge
    of a cut cell is split into its two half-cells, and any coarser triangle reaching a cut
    cell's corner would overlap one of the two cells sharing that corner's edges.
    """
    p = np.pad(cells, 1)
    h, w = cells.shape
    return (cells | p[:h, 1:w + 1] | p[2:, 1:w + 1] | p[1:h + 1, :w] | p[1:h + 1, 2:])


def grid_top(zp, inside, xs, ys, adaptive_mm=0.0, sdf=None, nested=False):
    """The cut top surface of a padded grid: the grid, its triangles and its directed outline.

    Runs :func:`cut_grid`, :func:`cell_cases`, :func:`whole_cells` and :func:`cut_cells`;
    returns ``(g, top_faces, seg)``: the :class:`CutGrid`, the (T, 3) triangles of its vertex
    ids and the (S, 2) directed boundary edges (the top on their left).
    """
    g = cut_grid(zp, inside, xs, ys, sdf)
    case, full, partial = cell_cases(g.inside)
    cut_faces, walls = cut_cells(g, case, partial)
    top_faces = np.concatenate([whole_cells(g, full, partial, adaptive_mm, nested)]
                               + cut_faces)
    seg = _outline(g, top_faces, walls, adaptive_mm > 0)
    return g, top_faces, seg
