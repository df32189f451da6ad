"""The cut solid: a height field on a base plate, or cut along a mask's outline.

:func:`build_solid` runs in phases, one helper each: the checked heights in mm
(:func:`_checked_heights`), the vertex grid with the cut points (:func:`_cut_grid`), the cells'
marching-squares cases (:func:`_cell_cases`), the triangles of the whole cells
(:func:`_whole_cells`) and of the cut cells with their wall segments (:func:`_cut_cells`), the
outline (:func:`_outline`), and the walls and bottom that close it (:func:`_closed_cut` or
:func:`nodes.mesh.topology.close_top`). The layout is described in :mod:`nodes.mesh`.
Phases 2 to 7 work on any padded grid (:func:`grid_solid`; the top alone:
:func:`_grid_top`), with the cut placed where a signed distance crosses zero: the forms and the
wrapped reliefs are built on them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graph.errors import InputDataError
from graph.types import Mesh

from ..jit import njit
from .rtin import plate_adaptive, rtin_triangles
from .topology import boundary_edges, close_top, drop_unused, flat_polygons

# Local point ids of a grid cell: corners 0..3 counter-clockwise seen from above starting at the
# bottom-left, then the midpoints of the edges 0-1 (4), 1-2 (5), 2-3 (6), 3-0 (7).
_WALK = (0, 4, 1, 5, 2, 6, 3, 7)


# Sane sizes for a printed or milled solid: 100 m at most on any side, and not so small that
# float32 STL coordinates lose the grid (an STL of a 1e30 mm plate is broken, not big).
MAX_MM = 100_000.0
MIN_WIDTH_MM = 0.1
MIN_BASE_MM = 0.001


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


def map_heights(z: np.ndarray, base_mm: float, depth_mm: float) -> np.ndarray:
    """Map heights linearly so that min(0, min z) -> base_mm and max z -> base_mm + depth_mm.

    A flat field (max z == min(0, min z)) maps to base_mm everywhere.
    """
    z = np.asarray(z, dtype=np.float64)
    if z.size == 0:
        return z.copy()
    z0 = min(0.0, float(z.min()))
    z1 = float(z.max())
    if not z1 > z0:
        return np.full(z.shape, float(base_mm))
    return base_mm + depth_mm * (z - z0) / (z1 - z0)


def _grid_coords(h: int, w: int, spacing: float):
    """x of the padded columns and y of the padded rows, in mm (ring on the picture's edge)."""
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


def _checked_heights(height, mask, width_mm, depth_mm, base_mm, crop):
    """Phase 1: check the inputs and map the used heights to mm.

    Returns ``(zmm, used, use_mask)``: heights in mm (0 where unused), the used samples, and
    whether the solid is cut along the mask.
    """
    z = np.asarray(height, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 1:
        raise InputDataError(f"height must be a non-empty H x W map, got shape {z.shape}",
                             field="height")
    h, w = z.shape
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != z.shape:
            raise InputDataError(f"mask is {mask.shape[1]}x{mask.shape[0]} but height is {w}x{h}",
                                 field="mask")
    if crop not in ("plate", "mask"):
        raise InputDataError(f"unknown crop {crop!r}", field="crop")
    if not base_mm > 0:
        raise InputDataError("base_mm must be > 0 (the solid needs a bottom)", field="base_mm")
    for name, value, lo in (("width_mm", width_mm, MIN_WIDTH_MM), ("depth_mm", depth_mm, 0.0),
                            ("base_mm", base_mm, MIN_BASE_MM)):
        if not (math.isfinite(value) and lo <= value <= MAX_MM):
            raise InputDataError(f"{value!r} mm is out of range: must be between {lo:g} and "
                                 f"{MAX_MM:g}", field=name)
    if width_mm * h / w > MAX_MM:
        raise InputDataError(f"a {w} x {h} px relief {width_mm:g} mm wide is "
                             f"{width_mm * h / w:g} mm tall, more than {MAX_MM:g} mm",
                             field="width_mm")
    use_mask = crop == "mask" and mask is not None
    if use_mask:
        if not mask.any():
            raise InputDataError("the mask is empty: there is nothing to cut out", field="mask")
        used = mask
    else:
        if mask is not None:
            z = np.where(mask, z, 0.0)  # background: the relief's ground level
        used = np.ones(z.shape, dtype=bool)
    bad = ~np.isfinite(z) & used
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputDataError(f"height holds {int(bad.sum())} non-finite value(s) inside the "
                             f"solid (first at row {r}, column {c})", field="height")
    zmm = np.empty_like(z)
    zmm[used] = map_heights(z[used], base_mm, depth_mm)
    zmm[~used] = 0.0
    return zmm, used, use_mask


@dataclass
class _Grid:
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


def _cut_grid(zp, inside, xs, ys, sdf=None) -> _Grid:
    """Phase 2: the padded vertex grid (pixel centres plus the ring on the picture's edge, at
    ``xs`` x ``ys`` mm), its inside points and the cut points on the edges leaving the inside:
    midway, or where the linear interpolation of ``sdf`` (a signed distance, <= 0 inside) along
    the edge is zero, kept at least 1% of the edge from either end."""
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
    g = _Grid(xs, ys, zp, inside, gid, hcut, vcut, hid, vid, n_grid, n_h, n_v)
    g.top = top
    return g


@njit(cache=True)
def _number_grid(zp, inside, hcut, vcut, xs, ys, sdf, has_sdf, gid, hid, vid, top):
    """Kernel of :func:`_cut_grid`: ids row by row (the inside grid points, then the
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


def _cell_cases(inside):
    """Phase 3: each cell's marching-squares case (corner flags), the whole cells and the cut
    (partly inside) cells."""
    inside = np.ascontiguousarray(inside, np.bool_)
    shape = (inside.shape[0] - 1, inside.shape[1] - 1)
    case = np.empty(shape, np.uint8)
    full, partial = np.empty(shape, np.bool_), np.empty(shape, np.bool_)
    _cases(inside, case, full, partial)
    return case, full, partial


@njit(cache=True, nogil=True)
def _cases(inside, case, full, partial):
    """Kernel of :func:`_cell_cases`: bit 0 the cell's bottom-left corner, then
    counter-clockwise (bottom-right, top-right, top-left)."""
    for i in range(case.shape[0]):
        for j in range(case.shape[1]):
            k = (np.uint8(inside[i + 1, j]) | (np.uint8(inside[i + 1, j + 1]) << 1)
                 | (np.uint8(inside[i, j + 1]) << 2) | (np.uint8(inside[i, j]) << 3))
            case[i, j] = k
            full[i, j] = k == 15
            partial[i, j] = k != 0 and k != 15


@njit(cache=True, nogil=True)
def _two_per_cell(gid, full, out):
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


def _whole_cells(g: _Grid, full, partial, adaptive_mm, nested=False):
    """Phase 4: triangles of the whole cells, two per cell, or adaptive (RTIN, ``nested``: its
    nested bound) away from the cut."""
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
    _two_per_cell(gid, full, out)
    return out


def _cut_cells(g: _Grid, case, partial):
    """Phase 5: triangles of the cut cells from the case tables, and the cut's directed wall
    segments (the inside on their left)."""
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


def _outline(g: _Grid, top_faces, walls, adaptive):
    """Phase 6: the top surface's directed boundary edges: found from the faces when adaptive,
    else the grid's outer ring where it belongs to the solid, then the cuts."""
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


def _closed_cut(g: _Grid, lab, top_faces, seg):
    """Phase 7 of a cut solid: walls straight down from the outline to Z = 0 and the flat
    bottom, the outline loops (outer ones counter-clockwise, holes clockwise) triangulated
    with no inner vertices, each 4-connected piece (``lab``: labels on the padded grid) on its
    own."""
    n_top = g.n_top
    top = g.top
    wa, wb = seg[:, 0], seg[:, 1]
    bottom = top.copy()
    bottom[:, 2] = 0.0
    verts = np.concatenate([top, bottom])
    group = np.empty(n_top, dtype=np.int64)
    group[:g.n_grid] = lab[g.inside]
    gh, gv = g.at_cuts(lab)
    if g.n_h:
        group[g.n_grid:g.n_grid + g.n_h] = gh
    if g.n_v:
        group[g.n_grid + g.n_h:] = gv
    bot_faces = flat_polygons(top[:, :2], wa, wb, group)[:, ::-1] + n_top
    ba, bb = wa + n_top, wb + n_top
    wall_faces = np.concatenate([np.stack([ba, bb, wb], 1), np.stack([ba, wb, wa], 1)])
    return verts, np.concatenate([top_faces, wall_faces, bot_faces])


def _dilate(cells: np.ndarray) -> np.ndarray:
    """A cell map grown by its four edge neighbours.

    That is enough to keep cut cells and the adaptive triangles apart: a cell across an edge
    of a cut cell is split into its two half-cells, and any coarser triangle reaching a cut
    cell's corner would overlap one of the two cells sharing that corner's edges.
    """
    p = np.pad(cells, 1)
    h, w = cells.shape
    return (cells | p[:h, 1:w + 1] | p[2:, 1:w + 1] | p[1:h + 1, :w] | p[1:h + 1, 2:])


def build_solid(height: np.ndarray, mask: np.ndarray | None = None, *, width_mm: float = 100.0,
                depth_mm: float = 5.0, base_mm: float = 2.0, crop: str = "plate",
                adaptive_mm: float = 0.0) -> Mesh:
    """Closed solid of a height field on a base plate.

    Parameters
    ----------
    height : (H, W) array
        The relief z in pixel units (+z toward the viewer), e.g. the solution of equation
        (variational) of the paper, z(u, v). Must be finite wherever it is used.
    mask : (H, W) bool array, optional
        Foreground. With ``crop="plate"`` the background is set to z = 0; with ``crop="mask"``
        the solid is cut along its outline.
    width_mm, depth_mm, base_mm : float
        X extent, relief depth above the plate and plate thickness, each at most MAX_MM
        (100 m; width >= 0.1 mm, base >= 0.001 mm), the Y extent width_mm * H / W too.
    crop : {"plate", "mask"}
    adaptive_mm : float
        0: one vertex per sample, two triangles per grid cell. > 0: the top is an adaptive
        triangulation (:func:`rtin_triangles`) whose vertical error at every sample is at most
        ``adaptive_mm``; the silhouette cut stays at full resolution, the highest sample stays
        a vertex.

    Returns
    -------
    Mesh
        Vertices in mm, faces counter-clockwise seen from outside; closed and oriented.
    """
    zmm, used, use_mask = _checked_heights(height, mask, width_mm, depth_mm, base_mm, crop)
    h, w = zmm.shape
    spacing = width_mm / w
    if adaptive_mm > 0 and not use_mask and min(h, w) >= 2:
        return plate_adaptive(zmm, spacing, float(adaptive_mm))
    xs, ys = _grid_coords(h, w, spacing)
    zp = np.pad(zmm, 1, mode="edge")
    if use_mask:
        from scipy import ndimage  # deferred: start-up of the command line

        inside = np.pad(used, 1, mode="edge")
        lab = np.pad(ndimage.label(used)[0], 1, mode="edge")
    else:
        inside, lab = np.ones(zp.shape, dtype=bool), None
    return grid_solid(zp, inside, xs, ys, (0.5 * width_mm, 0.5 * h * spacing), adaptive_mm,
                      labels=lab)


def _grid_top(zp, inside, xs, ys, adaptive_mm=0.0, sdf=None, nested=False):
    """Phases 2 to 6: the grid, the top surface's triangles and its directed outline."""
    g = _cut_grid(zp, inside, xs, ys, sdf)
    case, full, partial = _cell_cases(g.inside)
    cut_faces, walls = _cut_cells(g, case, partial)
    top_faces = np.concatenate([_whole_cells(g, full, partial, adaptive_mm, nested)]
                               + cut_faces)
    seg = _outline(g, top_faces, walls, adaptive_mm > 0)
    return g, top_faces, seg


def grid_solid(zp, inside, xs, ys, centre_xy, adaptive_mm=0.0, *, labels=None,
               sdf=None) -> Mesh:
    """Closed solid of a padded grid top surface (heights ``zp`` in mm at ``xs`` x ``ys``).

    Without ``labels`` every grid point is inside: the top over the grid's convex footprint,
    closed by walls and a bottom fan from ``centre_xy``. With ``labels`` (the 4-connected
    pieces of ``inside``, labelled on the padded grid) the solid is cut along the outline of
    ``inside`` (midway between grid points, or where ``sdf`` crosses zero), walls dropping
    vertically to Z = 0. ``adaptive_mm > 0`` simplifies the top as in :func:`build_solid`.
    """
    g, top_faces, seg = _grid_top(zp, inside, xs, ys, adaptive_mm, sdf)
    if labels is not None:
        verts, faces = _closed_cut(g, labels, top_faces, seg)
    else:
        solid = close_top(g.top, top_faces, centre_xy, seg)
        verts, faces = solid.vertices, solid.faces
    if adaptive_mm > 0 or labels is not None:  # drop the vertices no triangle uses any more
        return drop_unused(verts, faces)
    return Mesh(verts, faces)
