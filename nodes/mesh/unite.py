"""A relief's shell united with its object, with the part of the relief's sheet that stands clear
of everything left out of the boolean.

The shell (:func:`nodes.mesh.wrap.wrap_mesh`) is its outer sheet (the relief's surface, facing
``+z`` of the projection's frame, here the local frame), its inner side inside the object and
the walls between their outlines. A sheet triangle is clear when it faces up and lies strictly
above the object and above the inner side and the walls over its whole footprint
(:mod:`.clearance`, checked conservatively on a grid of sample-spacing cells). No boolean can
cut a clear triangle, and nothing lies above it, so the union keeps it as it is. The clear
triangles (``S``) are swapped for a stand-in of few triangles with the same boundary: walls
straight up from S's boundary loops to a level ``H`` above everything, closed there by a cone
to one point above ``H`` (one loop) or by a flat cap triangulated from the loops (several loops;
S's footprint checked to be one sheet: the cap covers the loops' area with counter-clockwise
triangles only). Whatever lies inside S and its stand-in lies above ``H`` or above S's own
triangles (a ray straight down from any other point meets neither), so outside the object and
the rest of the shell; manifold3d unites the smaller shell with the object, leaves the
stand-in untouched, and S is put back in its place. (Seen from above, S's boundary may cross
itself by a hair where the relief's sheet is pushed sideways along steep normals; the walls
and the cone cross there too, but only above S or above ``H``.)

The swap is checked: the stand-in must come back with all its triangles, its boundary exactly
S's boundary on the same points (equal to the bit). When a check fails (or too little of the
sheet is clear to gain anything), :func:`unite` unites the whole shell instead: the result is
the same solid either way.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..jit import njit
from .clearance import Grid
from .topology import boundary_edges, order_loops

MIN_CLEAR = 0.05  # below this share of the sheet's triangles standing clear: unite all
#: room reserved after S for the union's part, times the union's input sizes (a union larger
#: than that is appended instead: the same arrays, one copy more)
ROOM = 2


def shell_faces(n: int, sheet: np.ndarray, inner: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Faces of the closed shell over vertices ``outer (n) + inner (n)``: the sheet, the inner
    side reversed, and the walls along the outline ``seg`` (the sheet on the edges' left)."""
    a, b = seg[:, 0], seg[:, 1]
    return np.concatenate([sheet, inner[:, ::-1] + n, np.stack([b, a, a + n], 1),
                           np.stack([b, a + n, b + n], 1)])


def _manifold(verts, faces):
    import manifold3d

    return manifold3d.Manifold(manifold3d.Mesh64(np.require(verts, np.float64, ["C", "W"]),
                                                 np.require(faces, np.uint64, ["C", "W"])))


def _mesh(m) -> tuple[np.ndarray, np.ndarray]:
    out = m.to_mesh64()
    return (np.asarray(out.vert_properties, np.float64)[:, :3],
            np.asarray(out.tri_verts, np.int64))


def _world(p, R, c):
    """Local points to world ones, ``p @ R + c``, row by row (the same bits for a point
    whichever array holds it)."""
    return p[:, 0:1] * R[0] + p[:, 1:2] * R[1] + p[:, 2:3] * R[2] + c


def _shell_mesh(parts, faces, R, c):
    """The world vertices a face list uses, and the faces renumbered over them: ``parts`` are
    the vertex arrays whose concatenation the faces index, each (array, already world)."""
    sizes = np.cumsum([0] + [len(p) for p, _ in parts])
    used = np.zeros(sizes[-1], bool)
    used[faces.ravel()] = True
    ids = np.flatnonzero(used)
    remap = np.empty(sizes[-1], np.int64)  # read only where used
    remap[ids] = np.arange(len(ids))
    cuts = np.searchsorted(ids, sizes)
    verts = []
    for (p, world), lo, a, b in zip(parts, sizes[:-1], cuts[:-1], cuts[1:]):
        sel = ids[a:b] - lo
        verts.append(p[sel] if world else _world(p[sel], R, c))
    return np.concatenate(verts), remap[faces]


def _clear_sheet(outer, inner, sheet, inner_faces, seg, target_local, target_faces, spacing):
    """Which sheet triangles stand clear (module docstring), all in the local frame; the
    inner side's triangles ``inner_faces`` may be a future of them, waited for last."""
    grid = Grid.over(outer, spacing)
    margin = 1e-3 * spacing
    # a target triangle wholly below every sheet point less the margin can block no sheet
    # triangle (the test compares the cells' bounds with each one's lowest corner less the
    # margin): left out of the envelope, the answer is the same (the far side of the object)
    below = target_local[:, 2][target_faces].max(1) < float(outer[:, 2].min()) - margin
    grid.envelope(target_local, target_faces[~below])
    a, b = seg[:, 0], seg[:, 1]
    quads = np.stack([outer[a], outer[b], inner[a], inner[b]], 1).reshape(-1, 3)
    k = 4 * np.arange(len(seg))[:, None]
    grid.envelope(quads, np.concatenate([k + [1, 0, 2], k + [1, 2, 3]]))
    grid.envelope(inner, _ready(inner_faces))
    return grid.clear_above(outer, sheet, margin)


def _ready(faces):
    """An array, or a future's array once done."""
    return faces.result() if hasattr(faces, "result") else faces


def _member(a, b):
    """Per item of ``a`` (int64 keys): whether ``b`` holds it."""
    b = np.sort(b)
    i = np.minimum(np.searchsorted(b, a), max(len(b) - 1, 0))
    return (b[i] == a) if len(b) else np.zeros(len(a), bool)


def _unmatched(e, n):
    """The directed edges (a, b) of ``e`` whose reverse (b, a) is not in ``e``."""
    return e[~_member(e[:, 0] * n + e[:, 1], e[:, 1] * n + e[:, 0])]


def _edges(faces):
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


@njit(cache=True)
def _drop_touching(sheet, clear, points):
    """Unset ``clear`` for the triangles with a corner among ``points`` (flags per vertex)."""
    for f in range(sheet.shape[0]):
        if clear[f] and (points[sheet[f, 0]] or points[sheet[f, 1]] or points[sheet[f, 2]]):
            clear[f] = False


def _clear_part(sheet, clear, n, seg):
    """The clear triangles without pinched boundary vertices (a vertex where S meets itself
    only at a corner: its boundary would not be simple loops), and S's directed boundary edges
    (S on their left), found from the few other sheet triangles: the reverses of their own
    boundary edges, less the sheet's outline ``seg``, and the outline edges they lack."""
    outline = seg[:, 0] * n + seg[:, 1]
    while True:
        rest = _unmatched(_edges(sheet[~clear]), n)
        key = rest[:, 0] * n + rest[:, 1]
        edges = np.concatenate([rest[~_member(key, outline)][:, ::-1],
                                seg[~_member(outline, key)]])
        pinched = np.bincount(edges[:, 0], minlength=n) > 1
        if not pinched.any():
            return clear, edges
        clear = clear.copy()
        _drop_touching(sheet, clear, pinched)


@njit(cache=True, nogil=True)
def _take_part(sheet, clear, points, local, out_f, out_v):
    """S's triangles in order into the first rows of ``out_f``, on S's ``points`` numbered as
    first met (``local``: their number, -1 for none yet) and copied to ``out_v``; returns how
    many points."""
    k = 0
    m = 0
    for f in range(sheet.shape[0]):
        if clear[f]:
            for j in range(3):
                i = sheet[f, j]
                if local[i] < 0:
                    local[i] = m
                    out_v[m] = points[i]
                    m += 1
                out_f[k, j] = local[i]
            k += 1
    return m


class ShellNotSolid(ValueError):
    """The relief's shell is no solid on this target (the input's doing, reported to the user;
    any other failure, in this thread or a helper thread, is the program's)."""


def unite(obj_verts, obj_faces, outer, inner, sheet, inner_faces, seg, R, c, spacing,
          outer_w=None):
    """The object (world coordinates) united with the shell given in the local frame
    (``p @ R + c`` is world): ``outer``/``inner`` vertices (n each), the sheet's triangles
    (counter-clockwise seen from +z), the inner side's (likewise, as seen from +z) and the
    outline ``seg``; ``outer_w``, if given, the outer points in world coordinates.
    ``inner_faces`` may be a future (``concurrent.futures``) of the inner side's triangles:
    the object and most of the clearance grid are made while it runs. Returns (vertices,
    faces, whether the clear part was left out)."""
    import manifold3d

    n = len(outer)
    obj = _manifold(obj_verts, obj_faces)
    target_local = (obj_verts - c) @ R.T
    clear = _clear_sheet(outer, inner, sheet, inner_faces, seg, target_local, obj_faces, spacing)
    inner_faces = _ready(inner_faces)
    done = None
    if clear.mean() >= MIN_CLEAR:
        clear, edges = _clear_part(sheet, clear, n, seg)
        if clear.mean() >= MIN_CLEAR:
            done = _unite_without(obj, target_local, outer, inner, sheet, inner_faces, seg,
                                  clear, edges, R, c, outer_w)
    if done is not None:
        return done[0], done[1], True
    verts, faces = _shell_mesh([(outer, False), (inner, False)],
                               shell_faces(n, sheet, inner_faces, seg), R, c)
    sm = _manifold(verts, faces)
    if sm.status() != manifold3d.Error.NoError:
        raise ShellNotSolid(f"the relief's shell is not a solid ({sm.status()})")
    v, f = _mesh(obj + sm)
    return v, f, False


def _unite_without(obj, target_local, outer, inner, sheet, inner_faces, seg, clear, edges, R,
                   c, outer_w=None):
    """The union with the clear sheet triangles (S) swapped for a stand-in (module
    docstring), or None when a check fails."""
    import manifold3d

    n = len(outer)
    order, starts = order_loops(edges[:, 0], edges[:, 1], n)
    if starts[-1] != len(edges):
        return None
    loops = [order[a:b] for a, b in zip(starts[:-1].tolist(), starts[1:].tolist())]
    ring = order  # the boundary vertices, loop after loop: one lifted point each
    # everything lies below the level H; the stand-in's walls go straight up to it
    top = max(float(outer[:, 2].max()), float(target_local[:, 2].max()))
    xy = outer[ring, :2]
    a, b = edges[:, 0], edges[:, 1]
    if len(loops) == 1:
        # one loop (counter-clockwise: S on its left): the cap is a cone to a point above its
        # centroid, above everything (module docstring)
        xn = np.roll(xy, -1, 0)
        cross = xy[:, 0] * xn[:, 1] - xy[:, 1] * xn[:, 0]
        area = float(cross.sum())
        if not area > 0:
            return None
        centre = ((xy + xn) * cross[:, None]).sum(0) / (3.0 * area)
        k = np.arange(len(ring))
        cap = np.stack([k, np.roll(k, -1), np.full_like(k, len(ring))], 1)
        apex = [[centre[0], centre[1], top + 2.0]]
    else:
        cap = np.asarray(manifold3d.triangulate([np.ascontiguousarray(outer[lp, :2])
                                                 for lp in loops]), np.int64).reshape(-1, 3)
        # S's triangles all face up (checked when found clear); its projection is one sheet
        # when the boundary loops bound a region that the cap tiles: every cap triangle
        # counter-clockwise and their areas summing to the loops' (shoelace) area
        e1, e2 = xy[cap[:, 1]] - xy[cap[:, 0]], xy[cap[:, 2]] - xy[cap[:, 0]]
        a_cap = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        pa, pb = outer[a, :2], outer[b, :2]
        a_loops = float(np.sum(pa[:, 0] * pb[:, 1] - pa[:, 1] * pb[:, 0]))
        if not (a_cap > 0).all() or abs(a_cap.sum() - a_loops) > 1e-9 * abs(a_loops):
            return None
        apex = np.empty((0, 3))
    # lifted copies of the boundary vertices at the level H = top + 1 (and the cone's apex)
    slot = np.full(n, -1, np.int64)
    slot[ring] = np.arange(len(ring))
    up = np.concatenate([np.column_stack([xy, np.full(len(ring), top + 1.0)]), apex])
    la, lb = 2 * n + slot[a], 2 * n + slot[b]
    stand_in = np.concatenate([np.stack([a, b, lb], 1), np.stack([a, lb, la], 1), 2 * n + cap])
    rest = shell_faces(n, sheet[~clear], inner_faces, seg)
    if outer_w is None:  # S's points, the boundary ones matched by their bits
        outer_w = _world(outer, R, c)
    verts, faces = _shell_mesh([(outer_w, True), (inner, False), (up, False)],
                               np.concatenate([rest, stand_in]), R, c)
    sm = _manifold(verts, faces)
    if sm.status() != manifold3d.Error.NoError:
        return None
    # S goes first in the result, its points (the boundary ones included: the check below
    # finds the union's copies equal to the bit) numbered as met: a second thread writes it
    # while manifold3d unites (room is left for the union's part, else it is appended)
    n_s = int(clear.sum())
    room_f = ROOM * (len(faces) + obj.num_tri())
    room_v = ROOM * (len(verts) + obj.num_vert())
    out_f = np.empty((n_s + room_f, 3), np.int64)
    out_v = np.empty((n + room_v, 3))
    local = np.full(n, -1, np.int64)
    with ThreadPoolExecutor(1) as pool:
        s_job = pool.submit(_take_part, sheet, clear, outer_w, local, out_f, out_v)
        v, f = _mesh(obj + sm)
        m_s = s_job.result()
    # the stand-in comes back as it went in: its triangles are those with a lifted corner
    high = (v - c) @ R[2] > top + 0.5
    mine = high[f].any(1)
    if mine.sum() != len(stand_in):
        return None
    # its boundary (edges whose reverse it lacks) must be S's boundary, on the same points
    be = boundary_edges(f[mine], len(v))
    ids = np.unique(be)
    if len(ids) != len(ring) or len(be) != len(edges):
        return None
    key = {p.tobytes(): i for p, i in zip(outer_w[ring], ring.tolist())}
    back = np.full(len(v), -1, np.int64)
    for i in ids.tolist():
        j = key.get(v[i].tobytes())
        if j is None:
            return None
        back[i] = j
    want = np.sort(a * n + b)
    got = np.sort(back[be[:, 0]] * n + back[be[:, 1]])
    if not np.array_equal(want, got):
        return None
    # the union's part after S: its points less the lifted ones (the stand-in's alone) and
    # less S's boundary (S's own copies stand for them)
    kept = ~high
    kept[ids] = False
    n_kept = int(np.count_nonzero(kept))
    number = np.empty(len(v), np.int64)
    number[kept] = m_s + np.arange(n_kept)
    number[ids] = local[back[ids]]
    rest_f = number[f[~mine]]
    if len(rest_f) <= room_f and n_kept <= n + room_v - m_s:
        out_f[n_s:n_s + len(rest_f)] = rest_f
        out_v[m_s:m_s + n_kept] = v[kept]
        return out_v[:m_s + n_kept], out_f[:n_s + len(rest_f)]
    return (np.concatenate([out_v[:m_s], v[kept]]),
            np.concatenate([out_f[:n_s], rest_f]))
