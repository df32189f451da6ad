"""The relief as a printable solid: a watertight triangle mesh in millimetres.

The height field z (pixel units) becomes the top of a solid standing on a base plate. Geometry:

- One pixel spacing is ``s = width_mm / W`` millimetres. Pixel (row r, column c) covers the
  square ``[c s, (c+1) s] x [(H-r-1) s, (H-r) s]`` (x right, y up, row 0 at the top, as in the
  SPEC); the plate therefore spans exactly ``[0, width_mm] x [0, H s]``: X is ``width_mm``, Y
  follows the picture's aspect.
- The vertex grid sits at PIXEL CENTRES (one vertex per sample, no resampling), plus one ring of
  vertices on the picture's outer edge that repeats the nearest pixel's height (so the plate
  covers whole pixels, not just the span between the outer pixel centres).
- Heights map linearly: ``Z = base_mm + depth_mm * (z - z0) / (z1 - z0)`` with
  ``z0 = min(0, min z)`` and ``z1 = max z`` over the used pixels. Flat case (``z1 == z0``, e.g. an
  all-zero field): every top vertex sits at ``base_mm`` (a plain plate of that thickness).
- ``crop="plate"``: the whole rectangle. With a mask, background pixels are set to height 0 (the
  relief's ground level) and may hold NaN.
- ``crop="mask"``: the solid is cut along the silhouette. The mask is sampled at the vertices
  (pixel centres); the cut runs through the midpoints of grid edges joining a foreground and a
  background sample (marching squares, diagonal-only contacts kept apart), so its extents are
  exactly those of the mask's pixel squares; a cut point takes the height of its foreground end.
  Walls drop vertically from the cut to the bottom at Z = 0.
- The bottom is the plane Z = 0; all triangles are counter-clockwise seen from outside.

The topology is built directly with numpy and is closed (every edge shared by exactly two
triangles with opposite directions) by construction. manifold3d triangulates the flat bottom of
a cut solid from the outline loops alone (its triangulation keeps exactly the given edges, so it
closes against the walls) and checks solids in the tests and the benchmark (:func:`check_solid`).

Simplification (``simplify_mm > 0``) is an adaptive height-field triangulation (a
right-triangulated irregular network, :func:`rtin_triangles`): a triangle is kept whole only
when the plane through its corners is within ``simplify_mm`` of EVERY height sample it covers,
so the vertical bound holds by construction at all pixel centres. The highest sample stays a
vertex (exact Z extent); the silhouette cut and the cells next to it stay at full resolution (the
horizontal outline is never moved); the flat bottom is triangulated coarsely. On a plate the
grid's far edges are clipped rather than refined, so any picture size costs the same. Measured
against manifold3d's edge-collapse simplification (``Manifold.simplify``, bench/bench_mesh.py):
manifold3d bounds how far the surface moves in 3D, not vertically, overshot the asked vertical
error about twofold, kept more triangles and took over ten times as long.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from graph.errors import InputDataError
from graph.node import Choice, Float, In, Out, declare
from graph.types import Mesh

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

    spacing = width_mm / w
    if adaptive_mm > 0 and not use_mask and min(h, w) >= 2:
        return _plate_adaptive(zmm, spacing, float(adaptive_mm))
    xs, ys = _grid_coords(h, w, spacing)
    zp = np.pad(zmm, 1, mode="edge")
    inside = np.pad(used, 1, mode="edge") if use_mask else np.ones(zp.shape, dtype=bool)
    hp, wp = zp.shape

    # global ids: inside grid vertices, then cut midpoints of horizontal, then vertical edges
    gid = np.full(hp * wp, -1, dtype=np.int64)
    flat_in = inside.ravel()
    n_grid = int(flat_in.sum())
    gid[flat_in] = np.arange(n_grid)
    gid = gid.reshape(hp, wp)
    hcut = inside[:, :-1] != inside[:, 1:]
    vcut = inside[:-1, :] != inside[1:, :]
    n_h, n_v = int(hcut.sum()), int(vcut.sum())
    hid = np.full(hcut.shape, -1, dtype=np.int64)
    hid[hcut] = n_grid + np.arange(n_h)
    vid = np.full(vcut.shape, -1, dtype=np.int64)
    vid[vcut] = n_grid + n_h + np.arange(n_v)
    n_top = n_grid + n_h + n_v

    X, Y = np.meshgrid(xs, ys)
    top = np.empty((n_top, 3))
    top[:n_grid, 0] = X[inside]
    top[:n_grid, 1] = Y[inside]
    top[:n_grid, 2] = zp[inside]
    if n_h:
        r, c = np.nonzero(hcut)
        top[n_grid:n_grid + n_h, 0] = 0.5 * (xs[c] + xs[c + 1])
        top[n_grid:n_grid + n_h, 1] = ys[r]
        top[n_grid:n_grid + n_h, 2] = np.where(inside[r, c], zp[r, c], zp[r, c + 1])
    if n_v:
        r, c = np.nonzero(vcut)
        top[n_grid + n_h:, 0] = xs[c]
        top[n_grid + n_h:, 1] = 0.5 * (ys[r] + ys[r + 1])
        top[n_grid + n_h:, 2] = np.where(inside[r, c], zp[r, c], zp[r + 1, c])

    # cells: corner flags -> case
    case = (inside[1:, :-1].astype(np.uint8) | (inside[1:, 1:] << 1)
            | (inside[:-1, 1:] << 2) | (inside[:-1, :-1] << 3))
    full = case == 15
    partial = (case != 0) & ~full
    if adaptive_mm > 0:
        # cells next to the cut stay at full resolution: the cut cells' own triangles meet
        # whole cell edges there
        fine = _dilate(partial)
        # the highest sample stays a vertex: the Z extent remains exactly base + depth
        r, c = np.unravel_index(np.argmax(np.where(inside, zp, -np.inf)), zp.shape)
        fine[max(r - 1, 0):r + 1, max(c - 1, 0):c + 1] = True
        tri = rtin_triangles(zp, float(adaptive_mm), cells=full, fine=fine, xs=xs, ys=ys)
        faces = [gid.ravel()[tri]]
    else:
        c0, c1, c2, c3 = (gid[1:, :-1][full], gid[1:, 1:][full], gid[:-1, 1:][full],
                          gid[:-1, :-1][full])
        faces = [np.stack([np.stack([c0, c1, c2], 1), np.stack([c0, c2, c3], 1)], 1)
                 .reshape(-1, 3)]
    walls, cut_faces = [], []
    if partial.any():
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
    top_faces = np.concatenate(faces + cut_faces)
    if adaptive_mm > 0:
        seg = boundary_edges(top_faces, n_top)
    else:
        # the outer edge of the grid (ring) where it belongs to the solid, then the cuts
        p, q, kind, m = _border_pairs(hp, wp)
        fi = inside.ravel()
        gflat = gid.ravel()
        mid = np.where(kind == 0, hid.ravel()[np.minimum(m, hid.size - 1)],
                       vid.ravel()[np.minimum(m, vid.size - 1)])
        pin, qin = fi[p], fi[q]
        a = np.where(pin, gflat[p], mid)
        b = np.where(qin, gflat[q], mid)
        keep = pin | qin
        seg = np.concatenate([np.stack([a[keep], b[keep]], 1)] + walls)
    if not use_mask:
        solid = _close_top(top, top_faces, (0.5 * width_mm, 0.5 * h * spacing), seg)
        verts, faces = solid.vertices, solid.faces
    else:
        # bottom on Z = 0: the outline loops (outer ones counter-clockwise, holes clockwise)
        # triangulated as flat polygons with no inner vertices
        wa, wb = seg[:, 0], seg[:, 1]
        bottom = top.copy()
        bottom[:, 2] = 0.0
        verts = np.concatenate([top, bottom])
        # label each top vertex with the 4-connected piece of the mask it belongs to
        from scipy import ndimage  # deferred: start-up of the command line

        lab = np.pad(ndimage.label(used)[0], 1, mode="edge")
        group = np.empty(n_top, dtype=np.int64)
        group[:n_grid] = lab[inside]
        if n_h:
            r, c = np.nonzero(hcut)
            group[n_grid:n_grid + n_h] = np.where(inside[r, c], lab[r, c], lab[r, c + 1])
        if n_v:
            r, c = np.nonzero(vcut)
            group[n_grid + n_h:] = np.where(inside[r, c], lab[r, c], lab[r + 1, c])
        bot_faces = flat_polygons(top[:, :2], wa, wb, group)[:, ::-1] + n_top
        ba, bb = wa + n_top, wb + n_top
        wall_faces = np.concatenate([np.stack([ba, bb, wb], 1), np.stack([ba, wb, wa], 1)])
        faces = np.concatenate([top_faces, wall_faces, bot_faces])
    if adaptive_mm > 0 or use_mask:  # drop the vertices no triangle uses any more
        used = np.zeros(len(verts), dtype=bool)
        used[faces.ravel()] = True
        remap = np.cumsum(used) - 1
        verts, faces = verts[used], remap[faces]
    return Mesh(verts, faces)


@numba.njit(cache=True)
def _order_loops(wa, wb, n_vertices):
    """Chain directed boundary edges (each vertex has one outgoing edge) into loops: the
    vertices in loop order and the start of each loop."""
    nxt = np.full(n_vertices, -1, np.int64)
    for i in range(len(wa)):
        nxt[wa[i]] = wb[i]
    seen = np.zeros(n_vertices, np.bool_)
    order = np.empty(len(wa), np.int64)
    starts = np.empty(len(wa) + 1, np.int64)
    k = 0
    nl = 0
    for i in range(len(wa)):
        v = wa[i]
        if seen[v]:
            continue
        starts[nl] = k
        nl += 1
        while not seen[v]:
            seen[v] = True
            order[k] = v
            k += 1
            v = nxt[v]
    starts[nl] = k
    return order[:k], starts[:nl + 1]


def flat_polygons(xy: np.ndarray, wa: np.ndarray, wb: np.ndarray,
                  group: np.ndarray | None = None) -> np.ndarray:
    """Triangles (counter-clockwise seen from above) filling the region bounded by the
    directed edges wa -> wb (interior on their left), using only their vertices.

    The edges are chained into loops and triangulated by manifold3d, whose result always uses
    exactly the given edges, so it closes against the walls built on the same edges. ``group``
    (a label per vertex: the connected piece it bounds) lets each piece, its outline and its
    holes, be triangulated on its own, which keeps thousands of pieces fast.
    """
    import manifold3d

    order, starts = _order_loops(np.asarray(wa, np.int64), np.asarray(wb, np.int64), len(xy))
    bounds = list(zip(starts[:-1].tolist(), starts[1:].tolist()))
    if group is None:
        batches = [bounds]
    else:
        lab = np.asarray(group)[order[starts[:-1]]]
        by = np.argsort(lab, kind="stable")
        cut = np.nonzero(np.diff(lab[by]))[0] + 1
        batches = [[bounds[i] for i in part] for part in np.split(by, cut)]
    out = []
    for batch in batches:
        polys = [np.ascontiguousarray(xy[order[a:b]], dtype=np.float64) for a, b in batch]
        tri = np.asarray(manifold3d.triangulate(polys), dtype=np.int64).reshape(-1, 3)
        ids = np.concatenate([order[a:b] for a, b in batch])
        out.append(ids[tri])
    return np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)


def _dilate(cells: np.ndarray) -> np.ndarray:
    """A cell map grown by its four edge neighbours.

    That is enough to keep cut cells and the adaptive triangles apart: a cell across an edge
    of a cut cell is split into its two half-cells, and any coarser triangle reaching a cut
    cell's corner would overlap one of the two cells sharing that corner's edges.
    """
    p = np.pad(cells, 1)
    h, w = cells.shape
    return (cells | p[:h, 1:w + 1] | p[2:, 1:w + 1] | p[1:h + 1, :w] | p[1:h + 1, 2:])


def boundary_edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Directed edges (a, b) of ``faces`` whose reverse (b, a) no face holds."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    # in a surface every inner edge is used twice (once each way), a boundary edge once
    key = np.minimum(e[:, 0], e[:, 1]) * n_vertices + np.maximum(e[:, 0], e[:, 1])
    order = np.argsort(key, kind="stable")
    ks = key[order]
    once = np.ones(len(ks), dtype=bool)
    same = ks[1:] == ks[:-1]
    once[1:] &= ~same
    once[:-1] &= ~same
    return e[order[once]]


@numba.njit(cache=True)
def _count(sat, xmin, ymin, xmax, ymax):
    """Flagged cells among columns xmin..xmax-1, rows ymin..ymax-1 (summed-area table)."""
    return sat[ymax, xmax] - sat[ymin, xmax] - sat[ymax, xmin] + sat[ymin, xmin]


@numba.njit(cache=True)
def _outside(ax, ay, bx, by, cx, cy, hp, wp, sat_any):
    """True when the triangle's bounding box holds no cell of the surface."""
    xmin, ymin = min(ax, bx, cx), min(ay, by, cy)
    if xmin >= wp - 1 or ymin >= hp - 1:
        return True
    xmax, ymax = min(max(ax, bx, cx), wp - 1), min(max(ay, by, cy), hp - 1)
    return _count(sat_any, xmin, ymin, xmax, ymax) == 0


@numba.njit(cache=True)
def _tri_error(ax, ay, bx, by, cx, cy, z, xs, ys, hp, wp, sat_fine, sat_any, clip):
    """Largest vertical distance between the plane through a, b, c and the grid heights at
    the grid points in the triangle (positions xs[column], ys[row]: the border ring is closer
    than one spacing); inf if it overlaps a cell that must stay at full resolution, or crosses
    the grid's edge unless ``clip`` (then z extends past the grid and only the grid's points
    count); -1 if it covers no cell of the surface."""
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
    za, zb, zc = z[ay, ax], z[by, bx], z[cy, cx]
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
    return err


@numba.njit(cache=True)
def _rtin_level(err, n, s, diagonal, z, xs, ys, hp, wp, sat_fine, sat_any, clip):
    """Errors of the level's triangles, stored at their split points (hypotenuse midpoints),
    each at least the errors of its two children (which makes the extraction crack-free)."""
    n1 = n + 1
    nb_x = min(n // s, (wp - 2) // s + 1)
    nb_y = min(n // s, (hp - 2) // s + 1)
    h2 = s // 2
    for bi in range(nb_y):
        for bj in range(nb_x):
            x0, y0 = bj * s, bi * s
            for t in range(2 if diagonal else 4):
                if diagonal:
                    if (bi + bj) % 2 == 0:
                        ax, ay, bx, by = x0, y0, x0 + s, y0 + s
                        cx, cy = (x0 + s, y0) if t == 0 else (x0, y0 + s)
                    else:
                        ax, ay, bx, by = x0 + s, y0, x0, y0 + s
                        cx, cy = (x0, y0) if t == 0 else (x0 + s, y0 + s)
                else:
                    cx, cy = x0 + h2, y0 + h2
                    if t == 0:
                        ax, ay, bx, by = x0, y0, x0 + s, y0
                    elif t == 1:
                        ax, ay, bx, by = x0 + s, y0, x0 + s, y0 + s
                    elif t == 2:
                        ax, ay, bx, by = x0 + s, y0 + s, x0, y0 + s
                    else:
                        ax, ay, bx, by = x0, y0 + s, x0, y0
                m = ((ay + by) // 2) * n1 + (ax + bx) // 2
                e = err[m]
                if e < np.inf:
                    te = _tri_error(ax, ay, bx, by, cx, cy, z, xs, ys, hp, wp, sat_fine,
                                    sat_any, clip)
                    if te > e:
                        e = te
                # children (c, a, m') and (b, c, m'): split points mid(a, c), mid(b, c)
                if (ax + cx) % 2 == 0 and (ay + cy) % 2 == 0:
                    e = max(e, err[((ay + cy) // 2) * n1 + (ax + cx) // 2],
                            err[((by + cy) // 2) * n1 + (bx + cx) // 2])
                err[m] = e


@numba.njit(cache=True)
def _rtin_extract(err, n, tol, hp, wp, cells, sat_any, out):
    """Walk the hierarchy from the two top triangles; emit a triangle when its error is within
    ``tol``, or when it is a grid half-cell of one of ``cells``. Triangles are (a, b, c) with
    hypotenuse a-b; written counter-clockwise seen from above (y up = -row) as rows
    (ax, ay, bx, by, cx, cy) of ``out``; returns their number."""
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
        out[k, 0], out[k, 1], out[k, 2] = ax, ay, bx
        out[k, 3], out[k, 4], out[k, 5] = by, cx, cy
        k += 1
    return k


@numba.njit(cache=True)
def _clip_to_grid(tris, X, Y, zext, faces, zvert):
    """Clip triangles (rows ax, ay, bx, by, cx, cy) to the grid [0, X] x [0, Y] and fan the
    pieces. RTIN edges are axis-aligned or diagonal, so every crossing with a grid line is a
    grid point; its height is the triangle's plane there (linear along the crossed edge, so the
    two triangles sharing that edge agree). Writes faces (flat ids row * (X + 1) + column) and
    the vertex heights; returns the number of faces."""
    w1 = X + 1
    px = np.empty(8, np.int64)
    py = np.empty(8, np.int64)
    pz = np.empty(8)
    qx = np.empty(8, np.int64)
    qy = np.empty(8, np.int64)
    qz = np.empty(8)
    m = 0
    for t in range(tris.shape[0]):
        cnt = 3
        for i in range(3):
            px[i], py[i] = tris[t, 2 * i], tris[t, 2 * i + 1]
            pz[i] = zext[py[i], px[i]]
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
            zvert[py[i] * w1 + px[i]] = pz[i]
        for i in range(1, cnt - 1):
            area = (px[i] - px[0]) * (py[i + 1] - py[0]) - (py[i] - py[0]) * (px[i + 1] - px[0])
            if area == 0:
                continue
            faces[m, 0] = py[0] * w1 + px[0]
            faces[m, 1] = py[i] * w1 + px[i]
            faces[m, 2] = py[i + 1] * w1 + px[i + 1]
            m += 1
    return m


def _close_top(top: np.ndarray, top_faces: np.ndarray, centre_xy, seg=None) -> Mesh:
    """Walls down to Z = 0 under the boundary of a top surface over a convex footprint, and a
    bottom fan from ``centre_xy`` to every boundary edge (``seg``: the boundary edges, found
    if not given)."""
    n_top = len(top)
    if seg is None:
        seg = boundary_edges(top_faces, n_top)
    wa, wb = seg[:, 0], seg[:, 1]
    ring, inv = np.unique(seg.ravel(), return_inverse=True)
    n_ring = len(ring)
    bottom = np.zeros((n_ring + 1, 3))
    bottom[:n_ring, :2] = top[ring, :2]
    bottom[n_ring, :2] = centre_xy
    inv = inv.reshape(-1, 2)
    ba, bb = n_top + inv[:, 0], n_top + inv[:, 1]
    faces = np.concatenate([top_faces, np.stack([ba, bb, wb], 1), np.stack([ba, wb, wa], 1),
                            np.stack([np.full(len(seg), n_top + n_ring), bb, ba], 1)])
    return Mesh(np.concatenate([top, bottom]), faces)


def _plate_adaptive(zmm: np.ndarray, spacing: float, tol: float) -> Mesh:
    """Adaptive plate: RTIN on the pixel-centre grid (clipped at its far edges, so that sizes
    other than 2^k + 1 cost nothing extra), then the half-pixel ledge out to the picture's edge
    extruded from the grid's boundary edges, then walls and bottom."""
    h, w = zmm.shape
    X, Y = w - 1, h - 1
    n = 2
    while n < max(X, Y):
        n *= 2
    zext = np.pad(np.asarray(zmm, np.float64), ((0, n + 1 - h), (0, n + 1 - w)), mode="edge")
    fine = np.zeros((Y, X), dtype=bool)
    r, c = np.unravel_index(np.argmax(zmm), zmm.shape)  # the highest sample stays a vertex
    fine[max(r - 1, 0):r + 1, max(c - 1, 0):c + 1] = True
    sat_fine = np.zeros((h, w), dtype=np.int64)
    sat_fine[1:, 1:] = fine.astype(np.int64).cumsum(0).cumsum(1)
    sat_any = np.zeros((h, w), dtype=np.int64)
    sat_any[1:, 1:] = np.ones((Y, X), np.int64).cumsum(0).cumsum(1)
    coord = np.arange(n + 1, dtype=np.float64)
    err = np.zeros((n + 1) * (n + 1))
    s = 2
    while s <= n:
        _rtin_level(err, n, s, False, zext, coord, coord, h, w, sat_fine, sat_any, True)
        _rtin_level(err, n, s, True, zext, coord, coord, h, w, sat_fine, sat_any, True)
        s *= 2
    out = np.empty((2 * X * Y + 16, 6), dtype=np.int64)
    k = _rtin_extract(err, n, float(tol), h, w, np.ones((Y, X), np.bool_), sat_any, out)
    faces = np.empty((3 * k + 16, 3), dtype=np.int64)
    zvert = np.full(h * w, np.nan)
    m = _clip_to_grid(out[:k], X, Y, zext, faces, zvert)
    faces = faces[:m]
    used = np.zeros(h * w, dtype=bool)
    used[faces.ravel()] = True
    ids = np.nonzero(used)[0]
    remap = np.full(h * w, -1, dtype=np.int64)
    remap[ids] = np.arange(len(ids))
    faces = remap[faces]
    col, row = ids % w, ids // w
    verts = np.stack([(col + 0.5) * spacing, (h - row - 0.5) * spacing, zvert[ids]], 1)
    # the ledge between the outer pixel centres and the picture's edge
    seg = boundary_edges(faces, len(verts))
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
    for cc, rr, s1, s2 in ((0, 0, 0, 2), (X, 0, 1, 2), (0, Y, 0, 3), (X, Y, 1, 3)):
        v = int(remap[rr * w + cc])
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
    top_faces = np.concatenate([faces] + strips + [cf])
    return _close_top(allv, top_faces, (0.5 * w * spacing, 0.5 * h * spacing))


def rtin_triangles(z: np.ndarray, tol: float, cells: np.ndarray | None = None,
                   fine: np.ndarray | None = None, xs: np.ndarray | None = None,
                   ys: np.ndarray | None = None) -> np.ndarray:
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

    Returns
    -------
    (T, 3) int64 array of flat grid indices (row * wp + column), counter-clockwise with y up.
    """
    z = np.ascontiguousarray(z, dtype=np.float64)
    hp, wp = z.shape
    xs = np.arange(wp, dtype=np.float64) if xs is None else np.asarray(xs, np.float64)
    ys = np.arange(hp, dtype=np.float64) if ys is None else np.asarray(ys, np.float64)
    n = 2
    while n < max(hp, wp) - 1:
        n *= 2
    shape = (hp - 1, wp - 1)
    cells = np.ones(shape, dtype=np.bool_) if cells is None else np.asarray(cells, np.bool_)
    fine = np.zeros(shape, dtype=np.bool_) if fine is None else np.asarray(fine, np.bool_)

    def sat(flags):
        t = np.zeros((hp, wp), dtype=np.int64)
        t[1:, 1:] = flags.astype(np.int64).cumsum(0).cumsum(1)
        return t

    sat_fine, sat_any = sat(fine), sat(cells | fine)
    err = np.zeros((n + 1) * (n + 1))
    s = 2
    while s <= n:
        _rtin_level(err, n, s, False, z, xs, ys, hp, wp, sat_fine, sat_any, False)  # edge
        _rtin_level(err, n, s, True, z, xs, ys, hp, wp, sat_fine, sat_any, False)   # diagonal
        s *= 2
    out = np.empty((2 * (hp - 1) * (wp - 1), 6), dtype=np.int64)
    k = _rtin_extract(err, n, float(tol), hp, wp, cells, sat_any, out)
    xy = out[:k]
    return xy[:, 1::2] * wp + xy[:, 0::2]


@numba.njit(cache=True)
def _raster_top(verts, faces, x0, y0, spacing, h, w, out):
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
        cmin, rmin = max(cmin, 0), max(rmin, 0)
        cmax, rmax = min(cmax, w - 1), min(rmax, h - 1)
        tol = -1e-9 * det
        for r in range(rmin, rmax + 1):
            py = y0 - r * spacing
            for c in range(cmin, cmax + 1):
                px = x0 + c * spacing
                l1 = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay))
                l2 = ((bx - ax) * (py - ay) - (px - ax) * (by - ay))
                if l1 < tol or l2 < tol or det - l1 - l2 < tol:
                    continue
                zz = az + (l1 * (bz - az) + l2 * (cz - az)) / det
                if zz > out[r, c]:
                    out[r, c] = zz


def top_surface(mesh: Mesh, shape: tuple[int, int], width_mm: float) -> np.ndarray:
    """Height (mm) of a solid's upward-facing surface sampled at the pixel centres.

    The highest upward-facing triangle over each pixel centre of an H x W picture laid out as in
    :func:`build_solid`; NaN where no such triangle covers the centre.
    """
    h, w = shape
    spacing = width_mm / w
    out = np.full((h, w), -np.inf)
    _raster_top(np.ascontiguousarray(mesh.vertices, dtype=np.float64),
                np.ascontiguousarray(mesh.faces, dtype=np.int64),
                0.5 * spacing, (h - 0.5) * spacing, spacing, h, w, out)
    out[~np.isfinite(out)] = np.nan
    return out


def _to_manifold(mesh: Mesh):
    import manifold3d

    # manifold3d takes only writable C arrays (engine values are read-only)
    return manifold3d.Manifold(manifold3d.Mesh64(
        np.require(mesh.vertices, np.float64, ["C", "W"]),
        np.require(mesh.faces, np.uint64, ["C", "W"])))


def check_solid(mesh: Mesh) -> None:
    """Raise ``ValueError`` unless manifold3d accepts ``mesh`` as a closed oriented 2-manifold."""
    import manifold3d

    m = _to_manifold(mesh)
    if m.status() != manifold3d.Error.NoError:
        raise ValueError(f"not a closed oriented solid: {m.status()}")


def relief_mesh(height: np.ndarray, mask: np.ndarray | None = None, *, width_mm: float = 100.0,
                depth_mm: float = 5.0, base_mm: float = 2.0, crop: str = "plate",
                simplify_mm: float = 0.0) -> Mesh:
    """Watertight solid of a relief (the mesh node's function).

    ``simplify_mm = 0`` keeps every sample (two triangles per grid cell); ``simplify_mm > 0``
    triangulates the top adaptively (:func:`rtin_triangles`) so that it stays within
    ``simplify_mm`` vertically of every height sample, and the bottom coarsely.
    """
    return build_solid(height, mask, width_mm=width_mm, depth_mm=depth_mm, base_mm=base_mm,
                       crop=crop, adaptive_mm=simplify_mm)


@declare("mesh", version="1",
         inputs=[In("height", "height", doc="relief heights in pixel units"),
                 In("mask", "mask", optional=True, doc="foreground; crop: mask cuts along it")],
         outputs=[Out("mesh", "mesh", doc="watertight solid in mm")],
         params=[Float("width_mm", 100.0, "X extent of the solid in mm (Y follows the aspect)",
                       ge=MIN_WIDTH_MM, le=MAX_MM),
                 Float("depth_mm", 5.0, "relief depth above the plate in mm", ge=0, le=MAX_MM),
                 Float("base_mm", 2.0, "thickness of the base plate in mm", ge=MIN_BASE_MM,
                       le=MAX_MM),
                 Choice("crop", "plate", ("plate", "mask"),
                        "plate: the whole rectangle; mask: cut along the mask's outline"),
                 Float("simplify_mm", 0.0, "largest vertical deviation of a simplified top "
                       "(0 = keep every sample)", ge=0, le=MAX_MM)])
def mesh_node(height, mask, width_mm, depth_mm, base_mm, crop, simplify_mm, ctx=None):
    """Watertight, outward-facing solid: the relief on a base plate, in millimetres."""
    if crop == "mask" and mask is None and ctx is not None:
        ctx.warn("crop: mask without a mask input: the whole rectangle is used")
    if crop == "plate" and mask is not None and not mask.any() and ctx is not None:
        ctx.warn("the mask is empty: the solid is a plain base plate")
    elif ctx is not None and np.isfinite(height).all() and np.ptp(height) == 0:
        ctx.warn("the height field is flat: the solid is a plain base plate")
    return relief_mesh(height, mask, width_mm=width_mm, depth_mm=depth_mm, base_mm=base_mm,
                       crop=crop, simplify_mm=simplify_mm)
