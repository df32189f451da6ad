"""Reliefs on curved surfaces: a height field wrapped on a cylinder, a sphere cap, or an
existing object.

The relief's heights Z (mm, ``0..depth_mm``: ``map_heights`` with base 0; the mask's
background at 0) are measured along the surface normal. Each surface is a sheet of the sample
grid mapped into space, then closed into one solid:

- ``cylinder``: axis along +z through the origin, radius ``radius_mm``. The picture's width is
  the arc ``radius_mm * angle_deg`` (in radians) at the surface, so one pixel spacing is
  ``s = radius_mm * angle / W``; its height runs along the axis from z = 0 to ``H s``. Pixel
  column c sits at the angle ``(c + 0.5) s / radius_mm`` from +x (counter-clockwise seen from
  +z: the picture reads left to right from outside), a point at ``radius_mm + Z``. At 360
  degrees the sheet closes on itself; otherwise a ring of samples repeats the edge heights at
  0 and ``angle_deg``, as on a plate.
- ``sphere``: a cap about +z of a sphere of radius ``radius_mm`` centred at the origin. The
  circle inscribed in the picture spans ``angle_deg`` of arc (the cap's angular diameter):
  ``s = radius_mm * angle / min(W, H)``; a sample at distance d from the picture's centre, in
  direction a, lies at the polar angle d / radius_mm and azimuth a (an azimuthal equidistant
  map), at ``radius_mm + Z``. The picture outside that circle is not used.
- ``wall_mm > 0``: the solid is a shell: the same sheet at ``radius_mm - wall_mm`` inside,
  joined along the outline (a tube or ring at 360 degrees, a curved tile, a hollow dome).
  ``wall_mm = 0``: filled to the axis (a rod, or a pie-shaped sector), or, for a cap, closed
  by a cone to the point on the axis in the plane of the cap's rim.
- ``mesh``: the picture is projected on ``target`` along ``direction`` (its centre on the line
  through ``center``, its width ``width_mm``, up the world's +y, or +z when ``direction`` is
  near the y axis). Each sample takes the first surface point along its line where the surface
  faces the projection (normal within about 72 degrees of ``-direction``) and that point's
  smooth normal (crease 45 degrees); the outermost samples are left out, so that the outline
  is always cut between samples. The shell reaches from ``wall_mm`` inside the object out to
  the relief; manifold3d unites it with the object (:mod:`nodes.mesh.unite`).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from graph.errors import InputDataError, InputFileError
from graph.types import Mesh, bounds

from ..jit import njit
from .grid import cell_cases, cut_cells, cut_grid, grid_coords, grid_top, two_per_cell, whole_cells
from .solid import MAX_MM, MIN_WIDTH_MM, map_heights
from .unite import ShellNotSolid, unite

MIN_FACING = 0.3  # cos of the steepest surface a projected relief is placed on (~72 degrees)


def relief_depths(height, mask, depth_mm) -> np.ndarray:
    """Z in mm above the surface: 0 at min(0, min z), depth_mm at max z; background 0."""
    z = np.asarray(height, np.float64)
    if z.ndim != 2 or min(z.shape) < 1:
        raise InputDataError(f"height must be a non-empty H x W map, got shape {z.shape}",
                             field="height")
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != z.shape:
            raise InputDataError(f"mask is {mask.shape[1]}x{mask.shape[0]} but height is "
                                 f"{z.shape[1]}x{z.shape[0]}", field="mask")
        z = np.where(mask, z, 0.0)
    bad = ~np.isfinite(z)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputDataError(f"height holds {int(bad.sum())} non-finite value(s) (first at row "
                             f"{r}, column {c})", field="height")
    return map_heights(z, 0.0, depth_mm)


def _close_shell(outer: np.ndarray, faces: np.ndarray, seg: np.ndarray, inner=None,
                 partner=None, apexes=None, inner_faces=None) -> Mesh:
    """A closed solid from an open outer sheet (faces outward) and either an inner copy of it
    (``inner``: the same vertices moved inward; its faces reversed, or ``inner_faces``: another
    triangulation with the same outline) or, for each outline vertex, an apex vertex
    (``partner``: index into ``apexes``) the outline is fanned to; the band joins the outline
    to the inner copy or the apexes."""
    n = len(outer)
    a, b = seg[:, 0], seg[:, 1]
    if inner is not None:
        verts = np.concatenate([outer, inner])
        a2, b2 = a + n, b + n
        back = faces if inner_faces is None else inner_faces
        parts = [faces, back[:, ::-1] + n, np.stack([b, a, a2], 1), np.stack([b, a2, b2], 1)]
    else:
        verts = np.concatenate([outer, apexes])
        a2, b2 = partner[a] + n, partner[b] + n
        quad = a2 != b2
        parts = [faces, np.stack([b, a, a2], 1), np.stack([b, a2, b2], 1)[quad]]
    faces_all = np.concatenate(parts)
    used = np.zeros(len(verts), bool)
    used[faces_all.ravel()] = True
    remap = np.cumsum(used) - 1
    return Mesh(verts[used], remap[faces_all])


def _periodic_sheet(zp: np.ndarray):
    """A sheet closed around its columns: vertices row-major (rows x columns) and the
    triangles, counter-clockwise seen from +Z with rows top to bottom; its outline is the
    first and last rows."""
    hp, w = zp.shape
    ids = np.arange(hp * w).reshape(hp, w)
    right = np.roll(ids, -1, axis=1)
    bl, br, tr, tl = ids[1:], right[1:], right[:-1], ids[:-1]
    faces = np.stack([np.stack([bl, br, tr], -1), np.stack([bl, tr, tl], -1)], -2)
    top_row, bottom_row = ids[0], ids[-1]
    # outline edges with the sheet on their left: bottom row left to right, top row right to
    # left (seen from outside)
    seg = np.concatenate([np.stack([bottom_row, np.roll(bottom_row, -1)], 1),
                          np.stack([np.roll(top_row, -1), top_row], 1)])
    return faces.reshape(-1, 3), seg


def wrap_cylinder(z_mm: np.ndarray, radius_mm: float, angle_deg: float,
                  wall_mm: float) -> Mesh:
    """The relief Z (mm) on a cylinder (module docstring)."""
    h, w = z_mm.shape
    angle = math.radians(angle_deg)
    s = radius_mm * angle / w
    full = angle_deg >= 360.0
    if full:
        zp = np.pad(z_mm, ((1, 1), (0, 0)), mode="edge")
        xs = (np.arange(w) + 0.5) * s
        _, ys = grid_coords(h, w, s)
        faces, seg = _periodic_sheet(zp)
        X, Y = np.meshgrid(xs, ys)
        sheet = np.stack([X.ravel(), Y.ravel(), zp.ravel()], 1)
    else:
        xs, ys = grid_coords(h, w, s)
        zp = np.pad(z_mm, 1, mode="edge")
        g, faces, seg = grid_top(zp, np.ones(zp.shape, bool), xs, ys)
        sheet = g.top

    def place(p, r_off):
        phi = p[:, 0] / radius_mm
        r = radius_mm + r_off
        return np.stack([r * np.cos(phi), r * np.sin(phi), p[:, 1]], 1)

    outer = place(sheet, sheet[:, 2])
    if wall_mm > 0:
        return _close_shell(outer, faces, seg, inner=place(sheet, -wall_mm))
    # filled to the axis: one axis point per height
    yv, partner = np.unique(sheet[:, 1], return_inverse=True)
    apexes = np.stack([np.zeros_like(yv), np.zeros_like(yv), yv], 1)
    return _close_shell(outer, faces, seg, partner=partner, apexes=apexes)


def wrap_sphere(z_mm: np.ndarray, radius_mm: float, angle_deg: float, wall_mm: float) -> Mesh:
    """The relief Z (mm) on a sphere cap (module docstring)."""
    h, w = z_mm.shape
    alpha = 0.5 * math.radians(angle_deg)
    s = radius_mm * 2 * alpha / min(h, w)
    xs, ys = grid_coords(h, w, s)
    xs, ys = xs - 0.5 * w * s, ys - 0.5 * h * s
    zp = np.pad(z_mm, 1, mode="edge")
    X, Y = np.meshgrid(xs, ys)
    rho = radius_mm * alpha
    sdf = np.hypot(X, Y) - rho
    inside = sdf <= 1e-7 * s
    g, faces, seg = grid_top(zp, inside, xs, ys, 0.0, sdf)
    p = g.top

    def place(r_off):
        theta = np.hypot(p[:, 0], p[:, 1]) / radius_mm
        phi = np.arctan2(p[:, 1], p[:, 0])
        r = radius_mm + r_off
        st = np.sin(theta)
        return np.stack([r * st * np.cos(phi), r * st * np.sin(phi), r * np.cos(theta)], 1)

    outer = place(p[:, 2])  # the grid points outside the circle are dropped by _close_shell
    if wall_mm > 0:
        return _close_shell(outer, faces, seg, inner=place(-wall_mm))
    apex = np.array([[0.0, 0.0, radius_mm * math.cos(alpha)]])
    return _close_shell(outer, faces, seg, partner=np.zeros(len(p), np.int64), apexes=apex)


def load_target(path):
    """The target object as a welded, outward-oriented trimesh; refuses one that is not a
    closed solid (InputFileError naming ``target``)."""
    import trimesh

    from nodes.mesh_io import load_mesh

    try:
        v, f = load_mesh(path, to_view=False)  # the target's own millimetres
    except InputFileError as exc:
        raise InputFileError(str(exc).split(": ", 1)[-1], field="target") from None
    name = os.path.basename(os.fspath(path))
    lo, hi = bounds(np.asarray(v, np.float64))
    extent = float((hi - lo).max())
    if not MIN_WIDTH_MM <= extent <= MAX_MM:
        raise InputFileError(f"{name[:80]} is {extent:.3g} mm across: a target between "
                             f"{MIN_WIDTH_MM:g} and {MAX_MM:g} mm is needed", field="target")
    tm = trimesh.Trimesh(v, f, process=True)  # merges the duplicate vertices of STL files
    if not (tm.is_watertight and tm.is_winding_consistent):
        raise InputFileError(f"{name[:80]} is not a watertight solid (open edges or "
                             "inconsistent winding): the relief cannot be united with it",
                             field="target")
    if tm.volume < 0:
        tm.invert()
    return tm


def _frame(direction):
    d = np.asarray(direction, np.float64)
    n = np.linalg.norm(d)
    if not n > 0:
        raise InputDataError("direction must not be the zero vector", field="direction")
    d = d / n
    up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    v = up - (up @ d) * d
    v /= np.linalg.norm(v)
    u = np.cross(d, v)
    return u, v, -d


@njit(cache=True, nogil=True)
def _sheet_points(inside, hcut, vcut, xs, ys, surf, nrm, top, wall, R, c, outer, inner,
                  outer_w):
    """The shell's outer and inner points (local frame; the outer ones in world coordinates
    too), in the cut grid's order (inside grid points, then the horizontal and the vertical
    cut points): the surface point under each along the projection, moved along its normal
    by the relief's height or by ``-wall``. A cut point takes its inside end's surface point
    and normal, the point moved along that end's tangent plane to the cut's position."""
    h, w = inside.shape
    k = 0
    for part in range(3):
        for r in range(h if part != 2 else h - 1):
            for q in range(w if part != 1 else w - 1):
                if part == 0:
                    if not inside[r, q]:
                        continue
                    ri, qi = r, q
                elif part == 1:
                    if not hcut[r, q]:
                        continue
                    ri, qi = (r, q) if inside[r, q] else (r, q + 1)
                else:
                    if not vcut[r, q]:
                        continue
                    ri, qi = (r, q) if inside[r, q] else (r + 1, q)
                n0, n1, n2 = nrm[ri, qi, 0], nrm[ri, qi, 1], nrm[ri, qi, 2]
                bx, by, bz = xs[qi], ys[ri], surf[ri, qi]
                if part != 0:
                    dx, dy = top[k, 0] - bx, top[k, 1] - by
                    bz -= (n0 * dx + n1 * dy) / n2
                    bx, by = top[k, 0], top[k, 1]
                zk = top[k, 2]
                outer[k, 0], outer[k, 1], outer[k, 2] = bx + n0 * zk, by + n1 * zk, bz + n2 * zk
                inner[k, 0], inner[k, 1] = bx - n0 * wall, by - n1 * wall
                inner[k, 2] = bz - n2 * wall
                for d in range(3):
                    outer_w[k, d] = (outer[k, 0] * R[0, d] + outer[k, 1] * R[1, d]
                                     + outer[k, 2] * R[2, d] + c[d])
                k += 1


def _along_normal(inside, surf, nrm, *, outward=None, inward=0.0):
    """Per sample, the depth along the projection of the surface point moved along its
    normal, outward by the map ``outward`` if given, else inward by ``inward``; 0 outside
    ``inside``."""
    out = np.empty(surf.shape)
    zz = np.empty((0, 0)) if outward is None else np.ascontiguousarray(outward, np.float64)
    _along_normal_kernel(np.ascontiguousarray(inside), np.ascontiguousarray(surf),
                         np.ascontiguousarray(nrm), zz, float(inward), out)
    return out


@njit(cache=True, nogil=True)
def _along_normal_kernel(inside, surf, nrm, zz, k, out):
    by_map = zz.shape[0] > 0
    for r in range(surf.shape[0]):
        for q in range(surf.shape[1]):
            if not inside[r, q]:
                out[r, q] = 0.0
            elif by_map:
                out[r, q] = surf[r, q] + nrm[r, q, 2] * zz[r, q]
            else:
                out[r, q] = surf[r, q] - nrm[r, q, 2] * k
    return


def _inner_side(g, depth_in, full, partial, tol, cut_faces):
    """The inner side's triangles: RTIN's nested bound on the whole cells, then the cut
    cells'."""
    return np.concatenate([whole_cells(replace(g, zp=depth_in), full, partial, tol,
                                       nested=True)] + cut_faces)


def wrap_mesh(z_mm: np.ndarray, fg: np.ndarray, target, direction, center, width_mm,
              wall_mm: float, simplify_mm: float = 0.0) -> Mesh:
    """The relief Z (mm) projected on ``target`` (a trimesh from :func:`load_target`) and
    united with it (module docstring). ``simplify_mm > 0``: the relief's surface triangulated
    adaptively, within ``simplify_mm`` along the projection of every sample (the outline at
    full resolution)."""
    from nodes.render_mesh import corner_normals

    from .raster import hit_normals, raster_top

    h, w = z_mm.shape
    u, v, wv = _frame(direction)
    verts = np.asarray(target.vertices, np.float64)
    faces = np.asarray(target.faces, np.int64)
    c = (verts.min(0) + verts.max(0)) / 2 if center is None else np.asarray(center, np.float64)
    local = np.stack([(verts - c) @ u, (verts - c) @ v, (verts - c) @ wv], 1)
    if width_mm is None:
        width_mm = 0.8 * float(np.ptp(local[:, 0]))
    s = width_mm / w
    x0, y0 = -0.5 * w * s + 0.5 * s, 0.5 * h * s - 0.5 * s
    depth = np.full((h, w), -np.inf)
    fid = np.full((h, w), -1, np.int64)
    # only the foreground's samples are placed, less the picture's outermost ones (below): the
    # raster takes each row from its first such sample to its last, the normals those alone
    want = np.array(fg, bool)
    want[[0, -1], :] = False
    want[:, [0, -1]] = False
    placeable = bool(want.any())
    raster_top(np.ascontiguousarray(local), faces, x0, y0, s, h, w, depth, fid, rows=want)
    hit = np.isfinite(depth)
    xs = x0 + np.arange(w) * s
    ys = y0 - np.arange(h) * s
    # smooth normals at the hit points: barycentric mix of the face's corner normals
    want &= hit
    nrm = hit_normals(local, faces, corner_normals(local, faces, 45.0), fid, want, xs, ys)
    inside = want & (nrm[..., 2] >= MIN_FACING)
    # the picture's outermost samples are left out (above): the outline is always a cut, kept
    # at full resolution by the adaptive triangulations below, so that every side of the shell
    # shares it (and the grid keeps its size, which the adaptive triangulation's cost follows)
    if not inside.any():
        if min(h, w) < 3:
            raise InputDataError("the picture is too small to place (at least 3 x 3 samples)",
                                 field="height")
        if not placeable:
            raise InputDataError("the relief's foreground lies only on the picture's outermost "
                                 "samples, which are never placed (its outline runs inside "
                                 "them): leave a background border of one sample", field="mask")
        raise InputDataError("the projected picture does not meet the target where its "
                             "surface faces the projection: check direction, center and "
                             "width_mm", field="direction")
    depth[~hit] = 0.0
    surf = depth  # the surface's height along the projection (0 where none)
    # one cut grid for every side: the outline, the cut points and the cut cells are shared
    g = cut_grid(z_mm, inside, xs, ys)  # (its heights are read at inside samples only)
    case, full, partial = cell_cases(inside)
    cut_faces, walls = cut_cells(g, case, partial)
    seg = np.concatenate(walls)  # the outline (the picture's outer ring is never inside)
    # the inner side lies inside the object, hidden once united: triangulated adaptively
    # (RTIN's nested bound, within a quarter of the wall of its depth at every sample; the
    # outline and the cells next to it at full resolution, so it meets the outer side's
    # outline), in a second thread while this one builds the outer side (its kernels let go
    # of the interpreter; each side is computed alone, so the result never depends on it)
    depth_in = _along_normal(inside, surf, nrm, inward=float(wall_mm))
    with ThreadPoolExecutor(1) as pool:
        inner_job = pool.submit(_inner_side, g, depth_in, full, partial, 0.25 * wall_mm,
                                cut_faces)
        # per sheet vertex its surface point and normal, then the outer and inner points;
        # made by the second thread after the inner side when the outer side is adaptive too
        # (the longer job here)
        outer_l, inner_l, outer_w = (np.empty((g.n_top, 3)) for _ in range(3))
        R = np.stack([u, v, wv], 0)  # local -> world: p @ R + c
        points = (inside, g.hcut, g.vcut, xs, ys, surf, nrm, g.top, float(wall_mm), R, c,
                  outer_l, inner_l, outer_w)
        points_job = pool.submit(_sheet_points, *points) if simplify_mm > 0 else None
        if simplify_mm > 0:  # the outer side within simplify_mm along the projection
            outer_depth = _along_normal(inside, surf, nrm, outward=z_mm)
            whole = whole_cells(replace(g, zp=outer_depth), full, partial, simplify_mm)
            sheet_faces = np.concatenate([whole] + cut_faces)
        else:  # two triangles per whole cell, written straight into the sheet's array
            n_whole = 2 * int(np.count_nonzero(full))
            sheet_faces = np.empty((n_whole + sum(map(len, cut_faces)), 3), np.int64)
            two_per_cell(g.gid, full, sheet_faces)
            if cut_faces:
                np.concatenate(cut_faces, out=sheet_faces[n_whole:])
        if points_job is None:
            _sheet_points(*points)
        else:
            points_job.result()
        try:
            out_v, out_f, _ = unite(verts, faces, outer_l, inner_l, sheet_faces, inner_job, seg,
                                    R, c, s, outer_w)
        except ShellNotSolid as exc:
            raise InputDataError(str(exc), field="target") from None
    return Mesh(out_v, out_f)
