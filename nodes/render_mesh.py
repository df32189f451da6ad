"""Orthographic rendering of a triangle mesh into a normal image, a height field and a mask.

The paper works on normal images "sampled from an orthogonal view" of 3D scenes (its
introduction; Fig. mixture2 (a) is one, sampled from a dragon model). This module produces
them: the model is turned so that its ``up`` axis becomes the picture's up (+y), then rotated
by yaw, pitch and roll (:func:`view_rotation`), and looked at along -z; a z-buffer rasteriser
(numba) samples the visible surface at pixel centres. ``up: auto`` picks the axis from the
model's shape or its file's format (:func:`find_up`). Files are read by
:func:`nodes.mesh_io.load_mesh`.

The axes are those of docs/conventions.md: row 0 is the top of the picture, x to the right, y
up, z toward the viewer. The picture is ``size`` pixels wide; its height follows from the
aspect of the model's projected bounding box enlarged by ``margin``. Pixels are square.

Height: the visible depth z of each foreground pixel, in PIXEL units (model units times the same
scale as x and y), shifted so that the lowest visible point of the object is exactly 0; the
background is 0 too (tell them apart with the mask). Hence ``height >= 0`` everywhere, and
height_to_normals of the height agrees with the normals away from silhouettes and creases:
exactly inside faces with flat normals, up to the mesh's faceting with smooth ones.

Robustness for real scans: coincident vertices are welded, the winding of every connected patch
is made consistent by a walk over shared edges (edges shared by more than two faces are cut), and
every normal is turned toward the viewer (a triangle seen from behind, e.g. the inside of a scan
through a hole, gets its normal flipped). Smooth normals are averages of the neighbouring
face normals, weighted by their angles at the vertex, over the faces that differ by less than
``crease`` degrees (default 45: CAD edges stay sharp, scans stay smooth; 180 = plain vertex
normals), interpolated barycentrically over the visible triangle.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from graph.errors import InputDataError
from graph.node import Bool, Choice, Float, Int, Out, Path, declare
from graph.types import bounds

from .jit import njit
from .mesh_io import load_mesh

UP_AXES = ("y", "z", "x", "-x", "-y", "-z")

# Rows are the images of the model's x, y, z axes as columns: p_view = R_UP[up] @ p_model.
_R_UP = {
    "y": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "z": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "x": ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    "-x": ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
    "-y": ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
    "-z": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
}


# --------------------------------------------------------------------------------------------
# Finding the up axis (up: auto)

# the face of the bounding box a model stands on -> the up axis that points away from it
_STANDS_ON = {(1, -1): "y", (1, 1): "-y", (2, -1): "z", (2, 1): "-z", (0, -1): "x",
              (0, 1): "-x"}
# a model lying flat on that face (a plaque, a coin) is looked at from above with this up
_LIES_ON = {(2, -1): "y", (1, -1): "-z"}
# the file format's convention, where the shape tells nothing: 3D printing (STL) is Z-up; OBJ,
# PLY, OFF and glTF (whose specification says +y) models and scans are mostly Y-up
_FORMAT_UP = {".stl": "z"}
BASE_SHARE = 0.01  # a base is at least this share of the surface ...
BASE_LEAD = 3.0  # ... and this many times the next face's share
FLAT_RATIO = 0.5  # thinner than this times its smaller width across: lying flat


def base_shares(vertices, faces) -> dict[tuple[int, int], float]:
    """For each face (axis, side) of the model's bounding box, the share of the model's
    surface area lying flat against it: triangles within 10 degrees of parallel to that face,
    their centroid within 2% of the box's largest side from it (the winding is not used)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    area = np.linalg.norm(cross, axis=1)
    ok = np.isfinite(area) & (area > 0)
    if not ok.any():
        return {k: 0.0 for k in _STANDS_ON}
    cross, area, centre = cross[ok], area[ok], ((a + b + c) / 3.0)[ok]
    corners = np.concatenate([a[ok], b[ok], c[ok]])
    lo, hi = bounds(corners)
    tol = 0.02 * float((hi - lo).max())
    parallel = np.abs(cross) > np.cos(np.radians(10.0)) * area[:, None]
    total = float(area.sum())
    out = {}
    for axis, side in _STANDS_ON:
        plane = lo[axis] if side < 0 else hi[axis]
        near = np.abs(centre[:, axis] - plane) <= tol
        out[(axis, side)] = float(area[parallel[:, axis] & near].sum()) / total
    return out


def find_up(vertices, faces, path=None) -> str:
    """The up axis ``up: auto`` picks for a model: the rule documented in the README.

    1. A model that stands on a flat base (a statue's plinth, a bust's cut, a teapot's foot, a
       pawn): one face of its bounding box holds at least 1% of its surface lying flat against
       it, three times more than any other face. Up is the axis pointing away from that face;
       but a model thinner across that face than half its smaller width along it lies flat
       (a plaque, a coin): it is looked at from above (a base at -z: up y; at -y: up -z).
    2. Otherwise the file format's convention: z for STL (3D printing), y for OBJ, PLY, OFF and
       glTF (and with no file).

    The principal axes are not used: the longest one is the up axis of only three of the seven
    shared meshes (a teapot, a cow and a bunny are longer than they are tall).
    """
    shares = base_shares(vertices, faces)
    ranked = sorted(shares.items(), key=lambda kv: -kv[1])
    (face, best), (_, second) = ranked[0], ranked[1]
    if best >= BASE_SHARE and best >= BASE_LEAD * second:
        v = np.asarray(vertices, dtype=np.float64)
        v = v[np.isfinite(v).all(axis=1)]
        lo, hi = bounds(v)
        extent = hi - lo
        across = min(extent[i] for i in range(3) if i != face[0])
        if extent[face[0]] < FLAT_RATIO * across:
            if face in _LIES_ON:
                return _LIES_ON[face]
        else:
            return _STANDS_ON[face]
    ext = os.path.splitext(os.fspath(path))[1].lower() if path is not None else ""
    return _FORMAT_UP.get(ext, "y")


def axis_views(vertices, faces, size: int = 256, path=None) -> list[tuple]:
    """The model seen with each of the six ``up`` axes, as contact-sheet items
    ``(label, "height", height, note)``: the label is the ``up`` value to give, the note says
    which one ``up: auto`` picks (see :func:`find_up`)."""
    auto = find_up(vertices, faces, path)
    items = []
    for up in UP_AXES:
        r = render_mesh(vertices, faces, size=size, up=up)
        items.append((f"up: {up}", "height", np.where(r.mask, r.height, np.nan),
                      "picked by up: auto" if up == auto else ""))
    return items


# --------------------------------------------------------------------------------------------
# View


def view_rotation(up: str = "y", yaw: float = 0.0, pitch: float = 0.0,
                  roll: float = 0.0) -> np.ndarray:
    """The 3 x 3 rotation taking model coordinates to view coordinates.

    ``R = Rz(roll) @ Rx(pitch) @ Ry(yaw) @ R_up``: first the up mapping, then yaw about the
    picture's vertical axis, pitch about x, roll about z (degrees, right-handed).

    The up mapping is the smallest rotation taking the named model axis to +y:

    ======  ==========================  ==================================================
    up      model (x, y, z) goes to     meaning
    ======  ==========================  ==================================================
    y       (x, y, z)                   unchanged (Y-up models: most scans, glTF)
    z       (x, z, -y)                  Z-up models (CAD, 3D printing); the model's -y
                                        faces the viewer, like a "front" view
    x       (-y, x, z)                  quarter turn about z
    -x      (y, -x, z)                  quarter turn the other way
    -y      (-x, -y, z)                 half turn about z (upside down, front stays front)
    -z      (x, -z, y)                  the model's +y faces the viewer
    ======  ==========================  ==================================================

    Each of yaw, pitch and roll is a right-handed rotation of the model by that many degrees:
    yaw 90 turns the side that faced the viewer to the right (+z goes to +x) and shows the
    model's left side (-x); yaw 180 shows the back; pitch 90 tilts the top toward the viewer (a
    view from above); roll 90 turns the picture a quarter counter-clockwise.
    """
    if up not in _R_UP:
        raise InputDataError(f"up must be one of {', '.join(UP_AXES)}, got {up!r}", field="up")
    a, b, c = (math.radians(float(t)) for t in (yaw, pitch, roll))
    ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz @ rx @ ry @ np.array(_R_UP[up], dtype=np.float64)


@dataclass(frozen=True)
class MeshView:
    """Where a picture sits in view coordinates (the model rotated by ``rotation``).

    Pixel (row i, column j) has its centre at view ``x = x0 + (j + 0.5) / scale`` and
    ``y = y_top - (i + 0.5) / scale``; a foreground height h is view ``z = z0 + h / scale``.
    """

    rotation: np.ndarray
    scale: float
    x0: float
    y_top: float
    z0: float
    shape: tuple


@dataclass(frozen=True)
class Rendering:
    normals: np.ndarray  # H x W x 3 float32, background (0, 0, 0)
    height: np.ndarray  # H x W float32, pixel units, background 0, min over object 0
    mask: np.ndarray  # H x W bool
    view: MeshView
    face: np.ndarray  # H x W int32 index of the visible face, -1 on the background


# --------------------------------------------------------------------------------------------
# Mesh clean-up


def weld(vertices: np.ndarray, faces: np.ndarray, tol: float | None = None):
    """Merge vertices closer than about ``tol`` (default 1e-7 of the bounding box diagonal)
    and drop faces that collapse; unreferenced vertices are removed too.

    Returns ``(vertices, faces)`` with faces indexing the welded vertices.
    """
    used = np.unique(faces)
    v = vertices[used]
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    f = remap[faces]
    lo, hi = bounds(v)
    diag = float(np.linalg.norm(hi - lo))
    tol = diag * 1e-7 if tol is None else tol
    if tol > 0:
        q = np.round((v - lo) / tol).astype(np.int64)
        _, first, inverse = np.unique(q, axis=0, return_index=True, return_inverse=True)
        v = v[first]
        f = inverse.reshape(-1)[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return v, f[keep]


@njit(cache=True)
def _orient_walk(nfaces, adj_start, adj_face, adj_flip):
    """Breadth-first walk over edge-adjacent faces giving each face +1/-1 so that neighbours
    agree (``adj_flip`` = the shared edge runs the same way in both faces)."""
    sign = np.zeros(nfaces, dtype=np.int8)
    queue = np.empty(nfaces, dtype=np.int64)
    for seed in range(nfaces):
        if sign[seed] != 0:
            continue
        sign[seed] = 1
        head = 0
        tail = 1
        queue[0] = seed
        while head < tail:
            f = queue[head]
            head += 1
            for k in range(adj_start[f], adj_start[f + 1]):
                g = adj_face[k]
                if sign[g] == 0:
                    sign[g] = -sign[f] if adj_flip[k] else sign[f]
                    queue[tail] = g
                    tail += 1
    return sign


def orient_faces(faces: np.ndarray, nverts: int) -> np.ndarray:
    """Make the winding consistent within every edge-connected patch.

    Edges shared by exactly two faces connect them; where such an edge runs the same way in
    both faces one of them is reversed. Edges of one or more than two faces are boundaries.
    A patch keeps the winding of its first face (the renderer turns normals toward the viewer,
    so a patch that ends up inside-out is still drawn correctly).
    """
    nf = len(faces)
    a = faces.reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(a, b) * np.int64(nverts) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    new = np.ones(len(ks), dtype=bool)
    new[1:] = ks[1:] != ks[:-1]
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, len(ks)))
    pair = starts[counts == 2]
    e1, e2 = order[pair], order[pair + 1]
    f1, f2 = e1 // 3, e2 // 3
    flip = a[e1] == a[e2]
    ok = f1 != f2
    f1, f2, flip = f1[ok], f2[ok], flip[ok]
    src = np.concatenate([f1, f2])
    dst = np.concatenate([f2, f1])
    fl = np.concatenate([flip, flip])
    srt = np.argsort(src, kind="stable")
    adj_start = np.zeros(nf + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=nf), out=adj_start[1:])
    sign = _orient_walk(nf, adj_start, dst[srt], fl[srt])
    out = faces.copy()
    rev = sign < 0
    out[rev] = out[rev][:, ::-1]
    return out


@njit(cache=True)
def _corner_normals(faces, funit, angle, vstart, vcorner, cos_crease):
    nf = faces.shape[0]
    out = np.zeros((nf, 3, 3))
    for f in range(nf):
        for k in range(3):
            v = faces[f, k]
            sx = 0.0
            sy = 0.0
            sz = 0.0
            for idx in range(vstart[v], vstart[v + 1]):
                c = vcorner[idx]
                g = c // 3
                d = funit[f, 0] * funit[g, 0] + funit[f, 1] * funit[g, 1] + funit[f, 2] * funit[g, 2]
                if g == f or d >= cos_crease:
                    wgt = angle[g, c - 3 * g]
                    sx += wgt * funit[g, 0]
                    sy += wgt * funit[g, 1]
                    sz += wgt * funit[g, 2]
            n = math.sqrt(sx * sx + sy * sy + sz * sz)
            if n > 1e-12:
                out[f, k, 0] = sx / n
                out[f, k, 1] = sy / n
                out[f, k, 2] = sz / n
            else:
                out[f, k, 0] = funit[f, 0]
                out[f, k, 1] = funit[f, 1]
                out[f, k, 2] = funit[f, 2]
    return out


def corner_normals(vertices: np.ndarray, faces: np.ndarray, crease: float = 45.0) -> np.ndarray:
    """Smooth normals at the three corners of every face, (F, 3, 3).

    The normal at corner (f, v) is the mean of the unit normals of the faces around v, each
    weighted by its angle at v (so that long thin triangles do not dominate), over the faces
    whose normal is within ``crease`` degrees of face f's (f itself always counts): edges
    sharper than the crease stay sharp. ``crease >= 180`` gives plain vertex normals. The
    faces must be consistently wound (:func:`orient_faces`).
    """
    p0, p1, p2 = (vertices[faces[:, k]] for k in range(3))
    fn = np.cross(p1 - p0, p2 - p0)
    length = np.linalg.norm(fn, axis=1, keepdims=True)
    funit = np.divide(fn, length, out=np.zeros_like(fn), where=length > 0)
    angle = np.empty((len(faces), 3))
    for k, (a, b, c) in enumerate(((p0, p1, p2), (p1, p2, p0), (p2, p0, p1))):
        e1, e2 = b - a, c - a
        angle[:, k] = np.arctan2(np.linalg.norm(np.cross(e1, e2), axis=1),
                                 np.einsum("ij,ij->i", e1, e2))
    nv = len(vertices)
    flat = faces.reshape(-1)
    vcorner = np.argsort(flat, kind="stable")
    vstart = np.zeros(nv + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=nv), out=vstart[1:])
    cos_crease = -2.0 if crease >= 180 else math.cos(math.radians(crease))
    return _corner_normals(faces, funit, angle, vstart, vcorner, cos_crease)


# --------------------------------------------------------------------------------------------
# Rasterisation


@njit(cache=True)
def _rasterise(u, v, d, faces, height, width):
    """Z-buffer: for every pixel centre (j + 0.5, i + 0.5) the largest depth d over the
    triangles covering it (both windings), and that triangle's index (-1 where none)."""
    zbuf = np.full((height, width), -np.inf)
    fid = np.full((height, width), -1, dtype=np.int32)
    eps = 1e-9
    for f in range(faces.shape[0]):
        ia = faces[f, 0]
        ib = faces[f, 1]
        ic = faces[f, 2]
        ua = u[ia]
        va = v[ia]
        ub = u[ib]
        vb = v[ib]
        uc = u[ic]
        vc = v[ic]
        area = (ub - ua) * (vc - va) - (uc - ua) * (vb - va)
        if abs(area) < 1e-12:
            continue
        inv = 1.0 / area
        jmin = max(int(math.ceil(min(ua, ub, uc) - 0.5)), 0)
        jmax = min(int(math.floor(max(ua, ub, uc) - 0.5)), width - 1)
        imin = max(int(math.ceil(min(va, vb, vc) - 0.5)), 0)
        imax = min(int(math.floor(max(va, vb, vc) - 0.5)), height - 1)
        da = d[ia]
        db = d[ib]
        dc = d[ic]
        for i in range(imin, imax + 1):
            py = i + 0.5
            for j in range(jmin, jmax + 1):
                px = j + 0.5
                w0 = ((ub - px) * (vc - py) - (uc - px) * (vb - py)) * inv
                if w0 < -eps:
                    continue
                w1 = ((uc - px) * (va - py) - (ua - px) * (vc - py)) * inv
                if w1 < -eps:
                    continue
                w2 = 1.0 - w0 - w1
                if w2 < -eps:
                    continue
                z = w0 * da + w1 * db + w2 * dc
                if z > zbuf[i, j]:
                    zbuf[i, j] = z
                    fid[i, j] = f
    return zbuf, fid


@njit(cache=True)
def _shade(fid, zbuf, zmin, u, v, faces, fnormal, corner, smooth):
    """Per foreground pixel: the visible face's normal turned toward the viewer (flat), or the
    barycentric interpolation of its corner normals, turned the same way (smooth); and the
    height ``zbuf - zmin``."""
    rows, cols = fid.shape
    normals = np.zeros((rows, cols, 3), dtype=np.float32)
    height = np.zeros((rows, cols), dtype=np.float32)
    for i in range(rows):
        py = i + 0.5
        for j in range(cols):
            f = fid[i, j]
            if f < 0:
                continue
            height[i, j] = zbuf[i, j] - zmin
            fx = fnormal[f, 0]
            fy = fnormal[f, 1]
            fz = fnormal[f, 2]
            s = -1.0 if fz < 0.0 else 1.0  # a triangle seen from behind: flip toward the viewer
            fl = math.sqrt(fx * fx + fy * fy + fz * fz)
            fx = s * fx / fl
            fy = s * fy / fl
            fz = s * fz / fl
            if smooth:
                ia = faces[f, 0]
                ib = faces[f, 1]
                ic = faces[f, 2]
                px = j + 0.5
                area = (u[ib] - u[ia]) * (v[ic] - v[ia]) - (u[ic] - u[ia]) * (v[ib] - v[ia])
                w0 = ((u[ib] - px) * (v[ic] - py) - (u[ic] - px) * (v[ib] - py)) / area
                w1 = ((u[ic] - px) * (v[ia] - py) - (u[ia] - px) * (v[ic] - py)) / area
                w0 = min(max(w0, 0.0), 1.0)
                w1 = min(max(w1, 0.0), 1.0 - w0)
                w2 = 1.0 - w0 - w1
                nx = s * (w0 * corner[f, 0, 0] + w1 * corner[f, 1, 0] + w2 * corner[f, 2, 0])
                ny = s * (w0 * corner[f, 0, 1] + w1 * corner[f, 1, 1] + w2 * corner[f, 2, 1])
                nz = s * (w0 * corner[f, 0, 2] + w1 * corner[f, 1, 2] + w2 * corner[f, 2, 2])
                nz = max(nz, 0.0)  # interpolated past the silhouette: at most edge-on
                nl = math.sqrt(nx * nx + ny * ny + nz * nz)
                if nl > 1e-6:
                    fx = nx / nl
                    fy = ny / nl
                    fz = nz / nl
            normals[i, j, 0] = fx
            normals[i, j, 1] = fy
            normals[i, j, 2] = fz
    return normals, height


def render_mesh(vertices, faces, size: int = 512, up: str = "y", yaw: float = 0.0,
                pitch: float = 0.0, roll: float = 0.0, margin: float = 0.05,
                smooth: bool = True, crease: float = 45.0,
                max_pixels: int | None = None) -> Rendering:
    """Render a mesh orthographically along -z: normal image N, height field and mask.

    This samples the paper's input, a normal image N of a 3D model seen from an orthogonal
    view (Fig. mixture2 (a)), together with its height field.

    Parameters
    ----------
    vertices : (V, 3) array
        Vertex positions, model units.
    faces : (F, 3) int array
        Triangles; any winding, duplicates and holes are tolerated.
    size : int
        Width of the picture in pixels; the height follows from the aspect of the box.
    up : {'y', 'z', 'x', '-x', '-y', '-z', 'auto'}
        The model axis shown as the picture's up (:func:`view_rotation`); ``auto``: the one
        :func:`find_up` picks (without a file name: its format rule gives y).
    yaw, pitch, roll : float
        Degrees about the picture's y, x and z axes, applied in that order after ``up``.
    margin : float
        Fraction of the larger side of the projected bounding box added on every side.
    smooth : bool
        Interpolated vertex normals (True) or flat face normals (False).
    crease : float
        Degrees; with ``smooth``, neighbouring faces bent by more than this are not averaged.
    max_pixels : int, optional
        Refuse pictures larger than this (InputDataError) instead of exhausting memory.

    Returns
    -------
    Rendering
        ``normals`` (H, W, 3) float32 unit vectors facing the viewer (nz >= 0) with zero
        background, ``height`` (H, W) float32 in pixel units (lowest visible point and the
        background at 0), ``mask`` (H, W) bool, ``view`` (:class:`MeshView`) and ``face``.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    size = int(size)
    if size < 1:
        raise InputDataError(f"size must be at least 1 pixel, got {size}", field="size")
    if margin < 0:
        raise InputDataError(f"margin must be >= 0, got {margin}", field="margin")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputDataError("the mesh has no triangles", field="path")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputDataError("the mesh's faces index missing vertices", field="path")
    finite = np.isfinite(vertices).all(axis=1)
    if not finite.all():
        faces = faces[finite[faces].all(axis=1)]
        if len(faces) == 0:
            raise InputDataError("every vertex of the mesh is NaN or infinite", field="path")

    if up == "auto":
        up = find_up(vertices, faces)
    rot = view_rotation(up, yaw, pitch, roll)
    pv, fc = weld(vertices @ rot.T, faces)
    if len(fc) == 0:
        raise InputDataError("every triangle of the mesh is degenerate", field="path")
    lo, hi = bounds(pv)
    w, h = hi[0] - lo[0], hi[1] - lo[1]
    if not w > 0:
        raise InputDataError("the model has no width in this view (seen edge-on)", field="path")
    pad = float(margin) * max(w, h)
    scale = size / (w + 2 * pad)
    rows = max(1, int(round((h + 2 * pad) * scale)))
    if max_pixels is not None and rows * size > max_pixels:
        raise InputDataError(f"a {size} px wide view of this model is {size} x {rows} pixels, "
                             f"more than the limit of {max_pixels}", field="size")
    x0 = lo[0] - pad
    y_top = 0.5 * (lo[1] + hi[1]) + rows / (2 * scale)

    u = (pv[:, 0] - x0) * scale
    v = (y_top - pv[:, 1]) * scale
    d = pv[:, 2] * scale
    zbuf, fid = _rasterise(u, v, d, fc, rows, size)
    mask = fid >= 0
    if not mask.any():
        raise InputDataError("the model covers no pixel centre at this size", field="size")

    fc = orient_faces(fc, len(pv))
    fn = np.cross(pv[fc[:, 1]] - pv[fc[:, 0]], pv[fc[:, 2]] - pv[fc[:, 0]])
    cn = corner_normals(pv, fc, crease) if smooth else np.zeros((0, 3, 3))
    zmin = zbuf[mask].min()
    normals, height = _shade(fid, zbuf, zmin, u, v, fc, fn, cn, bool(smooth))
    view = MeshView(rotation=rot, scale=float(scale), x0=float(x0), y_top=float(y_top),
                    z0=float(zmin / scale), shape=(rows, size))
    return Rendering(normals=normals, height=height, mask=mask, view=view, face=fid)


# --------------------------------------------------------------------------------------------
# Node

VIEW_PARAMS = [
    Int("size", 512, "output width in pixels (height from the model's aspect)", ge=1, le=16384),
    Choice("up", "y", UP_AXES + ("auto",), "model axis shown as the picture's up (auto: "
           "a flat base's opposite, else z for STL and y for other formats)"),
    Float("yaw", 0.0, "degrees about the picture's vertical axis (180 = the back)",
          ge=-360, le=360),
    Float("pitch", 0.0, "degrees about the picture's x axis (90 = seen from above)",
          ge=-360, le=360),
    Float("roll", 0.0, "degrees about the viewing axis (counter-clockwise)", ge=-360, le=360),
    Float("margin", 0.05, "fraction of the projected box's larger side added on every side",
          ge=0.0, le=10.0),
    Bool("smooth", True, "interpolated vertex normals (false: flat face normals)"),
    Float("crease", 45.0, "degrees: sharper edges stay sharp in smooth normals (180 = off)",
          ge=0.0, le=180.0),
]


def outputs_of(r: Rendering) -> dict:
    return {"normals": r.normals, "height": r.height, "mask": r.mask}


@declare("render_mesh", version="1",
         outputs=[Out("normals", "normals", "unit normals facing the viewer, background zero"),
                  Out("height", "height", "visible depth in pixel units, lowest point 0"),
                  Out("mask", "mask", "true where the model covers the pixel centre")],
         params=[Path("path", "OBJ, STL, PLY, OFF or GLB file", required=True)] + VIEW_PARAMS)
def render_mesh_node(path, size, up, yaw, pitch, roll, margin, smooth, crease, ctx):
    """Orthographic view along -z of a 3D model: normal image, height field (pixel units) and
    mask."""
    vertices, faces = load_mesh(path, ctx)
    if up == "auto":
        up = find_up(vertices, faces, path)
    return outputs_of(render_mesh(vertices, faces, size=size, up=up, yaw=yaw, pitch=pitch,
                                  roll=roll, margin=margin, smooth=smooth, crease=crease,
                                  max_pixels=ctx.max_pixels))
