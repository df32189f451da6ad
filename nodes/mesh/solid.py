"""The relief solid: a height field on a base plate, or cut along a mask's outline.

:func:`build_solid` checks the inputs and maps the used heights to mm
(:func:`checked_heights`), builds the cut top surface of the padded grid
(:func:`nodes.mesh.grid.grid_top`) and closes it: walls down from the outline and a flat bottom
(:func:`_closed_cut`), or, on a whole plate, :func:`nodes.mesh.topology.close_top`.
:func:`grid_solid` closes any padded grid top that way, the cut placed where a signed distance
crosses zero: the forms are built on it. The layout is described in :mod:`nodes.mesh`.
"""

from __future__ import annotations

import math

import numpy as np

from graph.errors import InputDataError
from graph.types import Mesh

from ..regions import label4
from .grid import CutGrid, grid_coords, grid_top
from .rtin import plate_adaptive
from .topology import close_top, drop_unused, flat_polygons


# Sane sizes for a printed or milled solid: 100 m at most on any side, and not so small that
# float32 STL coordinates lose the grid (an STL of a 1e30 mm plate is broken, not big).
MAX_MM = 100_000.0
MIN_WIDTH_MM = 0.1
MIN_BASE_MM = 0.001


def map_heights(z: np.ndarray, base_mm: float, depth_mm: float,
                out: np.ndarray | None = None) -> np.ndarray:
    """Map heights linearly so that min(0, min z) -> base_mm and max z -> base_mm + depth_mm.

    A flat field (max z == min(0, min z)) maps to base_mm everywhere. ``out``: a float64 array
    of z's shape to write the result into (it may be z itself), with no full-size temporaries;
    the numbers are the same either way.
    """
    z = np.asarray(z, dtype=np.float64)
    if out is None:
        out = np.empty(z.shape)
    elif out.dtype != np.float64 or out.shape != z.shape:
        raise ValueError(f"out must be float64 of shape {z.shape}, got {out.dtype} {out.shape}")
    if z.size == 0:
        return out
    z0 = min(0.0, float(z.min()))
    z1 = float(z.max())
    if not z1 > z0:
        out[...] = float(base_mm)
        return out
    # base_mm + depth_mm * (z - z0) / (z1 - z0), one operation at a time in that order
    np.subtract(z, z0, out=out)
    np.multiply(depth_mm, out, out=out)
    np.divide(out, z1 - z0, out=out)
    np.add(base_mm, out, out=out)
    return out


def checked_heights(height, mask, width_mm, depth_mm, base_mm, crop):
    """Check the inputs of a relief solid and map the used heights to mm.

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
        _check_finite(z, mask)
        zmm = np.empty_like(z)
        zmm[mask] = map_heights(z[mask], base_mm, depth_mm)
        zmm[~mask] = 0.0
        return zmm, mask, use_mask
    # every sample is used: map in place, into a copy of our own (never into the caller's)
    own = not (isinstance(height, np.ndarray) and np.may_share_memory(z, height))
    if mask is not None:
        z = np.where(mask, z, 0.0)  # background: the relief's ground level
        own = True
    _check_finite(z, None)
    zmm = map_heights(z, base_mm, depth_mm, out=z if own else np.empty(z.shape))
    return zmm, np.ones(z.shape, dtype=bool), use_mask


def _check_finite(z, used):
    """Raise if a used sample of z (all if ``used`` is None) is not finite."""
    if used is None:  # min and max are finite exactly when every value is
        if z.size == 0 or (np.isfinite(z.min()) and np.isfinite(z.max())):
            return
        bad = ~np.isfinite(z)
    else:
        bad = ~np.isfinite(z) & used
        if not bad.any():
            return
    r, c = np.argwhere(bad)[0]
    raise InputDataError(f"height holds {int(bad.sum())} non-finite value(s) inside the "
                         f"solid (first at row {r}, column {c})", field="height")


def _closed_cut(g: CutGrid, lab, top_faces, seg):
    """The walls and bottom of a cut solid: walls straight down from the outline to Z = 0, and
    the flat bottom, the outline loops (outer ones counter-clockwise, holes clockwise)
    triangulated with no inner vertices, each 4-connected piece (``lab``: labels on the padded
    grid) on its own."""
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
    zmm, used, use_mask = checked_heights(height, mask, width_mm, depth_mm, base_mm, crop)
    h, w = zmm.shape
    spacing = width_mm / w
    if adaptive_mm > 0 and not use_mask and min(h, w) >= 2:
        return plate_adaptive(zmm, spacing, float(adaptive_mm))
    xs, ys = grid_coords(h, w, spacing)
    zp = np.pad(zmm, 1, mode="edge")
    if use_mask:
        inside = np.pad(used, 1, mode="edge")
        lab = np.pad(label4(used)[0], 1, mode="edge")
    else:
        inside, lab = np.ones(zp.shape, dtype=bool), None
    return grid_solid(zp, inside, xs, ys, (0.5 * width_mm, 0.5 * h * spacing), adaptive_mm,
                      labels=lab)


def grid_solid(zp, inside, xs, ys, centre_xy, adaptive_mm=0.0, *, labels=None,
               sdf=None) -> Mesh:
    """Closed solid of a padded grid top surface (heights ``zp`` in mm at ``xs`` x ``ys``).

    Without ``labels`` every grid point is inside: the top over the grid's convex footprint,
    closed by walls and a bottom fan from ``centre_xy``. With ``labels`` (the 4-connected
    pieces of ``inside``, labelled on the padded grid) the solid is cut along the outline of
    ``inside`` (midway between grid points, or where ``sdf`` crosses zero), walls dropping
    vertically to Z = 0. ``adaptive_mm > 0`` simplifies the top as in :func:`build_solid`.
    """
    g, top_faces, seg = grid_top(zp, inside, xs, ys, adaptive_mm, sdf)
    if labels is not None:
        verts, faces = _closed_cut(g, labels, top_faces, seg)
    else:
        solid = close_top(g.top, top_faces, centre_xy, seg)
        verts, faces = solid.vertices, solid.faces
    if adaptive_mm > 0 or labels is not None:  # drop the vertices no triangle uses any more
        return drop_unused(verts, faces)
    return Mesh(verts, faces)
