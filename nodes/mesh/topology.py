"""Topology of closed solids: boundary edges, loops, flat polygons, walls and bottoms, checks.

Every solid here is closed by construction (every edge shared by exactly two triangles with
opposite directions). manifold3d triangulates flat polygons from their outline loops alone (its
triangulation keeps exactly the given edges, so it closes against walls built on the same
edges) and checks solids (:func:`check_solid`).
"""

from __future__ import annotations

import numpy as np

from graph.types import Mesh, bounds

from ..jit import njit


@njit(cache=True)
def _order_loops(wa, wb, n_vertices):
    """Chain directed boundary edges (each vertex has one outgoing edge) into loops: the
    vertices in loop order and the start of each loop (numba kernel)."""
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


def order_loops(wa: np.ndarray, wb: np.ndarray, n_vertices: int):
    """Chain directed edges wa -> wb (each vertex has at most one outgoing edge) into loops.

    Returns the vertices in loop order and the start of each loop (plus the end).
    """
    return _order_loops(np.asarray(wa, np.int64), np.asarray(wb, np.int64), n_vertices)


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

    order, starts = order_loops(wa, wb, len(xy))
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


def face_edges(faces: np.ndarray) -> np.ndarray:
    """The directed edges (a, b) of ``faces``: every triangle's three, its first edges, then
    its second ones, then its third ones."""
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def edges_used_once(e: np.ndarray, n_vertices: int) -> np.ndarray:
    """The rows of the directed edges ``e`` whose pair of vertices no other row holds (either
    way round), ordered by that pair (smaller id, then larger)."""
    key = np.minimum(e[:, 0], e[:, 1]) * n_vertices + np.maximum(e[:, 0], e[:, 1])
    order = np.argsort(key, kind="stable")
    ks = key[order]
    once = np.ones(len(ks), dtype=bool)
    same = ks[1:] == ks[:-1]
    once[1:] &= ~same
    once[:-1] &= ~same
    return e[order[once]]


def boundary_edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """The directed edges (a, b) of ``faces`` that one face alone uses: a surface's boundary,
    where every inner edge is used twice (once each way). Ordered as :func:`edges_used_once`.
    """
    return edges_used_once(face_edges(faces), n_vertices)


def close_top(top: np.ndarray, top_faces: np.ndarray, centre_xy, seg=None) -> Mesh:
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


def drop_unused(verts: np.ndarray, faces: np.ndarray) -> Mesh:
    """The mesh without the vertices no triangle uses (the others keep their order)."""
    used = np.zeros(len(verts), dtype=bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    return Mesh(verts[used], remap[faces])


def to_manifold(mesh: Mesh):
    """The mesh as a ``manifold3d.Manifold`` (its status tells whether it is a solid)."""
    import manifold3d

    # manifold3d takes only writable C arrays (engine values are read-only)
    return manifold3d.Manifold(manifold3d.Mesh64(
        np.require(mesh.vertices, np.float64, ["C", "W"]),
        np.require(mesh.faces, np.uint64, ["C", "W"])))


@njit(cache=True, nogil=True)
def _unpaired_edges(faces, n_vertices):
    """How many vertices break a closed oriented surface: at a vertex ``a`` the edges leaving
    it must lead to exactly the vertices whose edges enter it, each once (every edge (a, b)
    held once, and its reverse (b, a) once). Counting sorts give each vertex's leaving and
    entering edges; a stamp per vertex compares the two lists in linear time (numba kernel).
    """
    m = faces.shape[0] * 3
    out_start = np.zeros(n_vertices + 1, np.int64)
    in_start = np.zeros(n_vertices + 1, np.int64)
    for f in range(faces.shape[0]):
        for k in range(3):
            out_start[faces[f, k] + 1] += 1
            in_start[faces[f, (k + 1) % 3] + 1] += 1
    for v in range(n_vertices):
        out_start[v + 1] += out_start[v]
        in_start[v + 1] += in_start[v]
    out_fill = out_start[:-1].copy()
    in_fill = in_start[:-1].copy()
    out_to = np.empty(m, np.int64)
    in_from = np.empty(m, np.int64)
    for f in range(faces.shape[0]):
        for k in range(3):
            a, b = faces[f, k], faces[f, (k + 1) % 3]
            out_to[out_fill[a]] = b
            out_fill[a] += 1
            in_from[in_fill[b]] = a
            in_fill[b] += 1
    stamp = np.full(n_vertices, -1, np.int64)  # a: leaves a; -2 - a: also enters a
    bad = 0
    for a in range(n_vertices):
        ok = out_start[a + 1] - out_start[a] == in_start[a + 1] - in_start[a]
        for i in range(out_start[a], out_start[a + 1]):
            b = out_to[i]
            if b == a or stamp[b] == a:  # a loop, or (a, b) twice
                ok = False
            stamp[b] = a
        for i in range(in_start[a], in_start[a + 1]):
            c = in_from[i]
            if stamp[c] != a:  # (c, a) without (a, c), or (c, a) twice
                ok = False
            stamp[c] = -2 - a
        if not ok:
            bad += 1
    return bad


@njit(cache=True, nogil=True)
def _volume(v, faces):
    """The signed volume enclosed by the triangles (divergence theorem: the sum of the
    tetrahedra from the origin, a . (b x c) / 6), in one pass (numba kernel)."""
    total = 0.0
    for f in range(faces.shape[0]):
        a, b, c = v[faces[f, 0]], v[faces[f, 1]], v[faces[f, 2]]
        total += (a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2])
                  + a[2] * (b[0] * c[1] - b[1] * c[0]))
    return total / 6.0


def solid_problem(mesh: Mesh) -> str | None:
    """Why ``mesh`` is not a printable solid, or ``None``: it must have triangles, finite
    vertices, every edge shared by exactly two triangles in opposite directions (closed and
    consistently oriented) and a positive enclosed volume, seen from outside (outward-facing
    triangles). Linear in the triangles; run on every solid a node hands on."""
    v = np.ascontiguousarray(mesh.vertices, np.float64)
    f = np.ascontiguousarray(mesh.faces, np.int64)
    if len(f) == 0:
        return "it has no triangles"
    if not np.isfinite(v).all():
        return "it has vertices that are not finite"
    if f.min() < 0 or f.max() >= len(v):
        return "its triangles name vertices it does not have"
    bad = _unpaired_edges(f, len(v))
    if bad:
        return f"it is not watertight (open or repeated edges at {bad} vertices)"
    volume = _volume(v, f)
    lo, hi = bounds(v)
    extent = float((hi - lo).max())
    if not volume > 1e-9 * extent ** 3:
        return (f"its volume is {volume:.3g} mm^3, not positive" if volume <= 0 else
                f"its volume ({volume:.3g} mm^3) is next to nothing for its size ({extent:.3g} mm)")
    return None


def check_solid(mesh: Mesh) -> None:
    """Raise ``ValueError`` unless manifold3d accepts ``mesh`` as a closed oriented 2-manifold."""
    import manifold3d

    m = to_manifold(mesh)
    if m.status() != manifold3d.Error.NoError:
        raise ValueError(f"not a closed oriented solid: {m.status()}")
