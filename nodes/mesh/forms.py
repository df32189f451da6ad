"""Forms of the relief solid: sunken reliefs, shaped plates, plates fitted to the object, offset
outlines and rims.

Every form is a height field on a padded sample grid (pixel centres, plus a ring of points on
the plate's edge) whose footprint is the part where a signed distance (mm, <= 0 inside) says
"inside"; :func:`nodes.mesh.solid.grid_solid` cuts it where that distance crosses zero and
closes it, so each form is closed and oriented by construction, like the plain plate.

- ``style="sunken"``: the plate's top is the highest level, ``base_mm + depth_mm``; the
  object (the mask's foreground) is carved into it, its heights mapped exactly as a raised
  relief's (lowest at ``base_mm``), so the depth below the top is ``depth_mm`` minus the
  raised height. ``groove_mm`` lowers the plate to the relief's ground level over that width
  around the outline. A level change between neighbouring samples is a wall one sample
  spacing wide.
- ``plate``: ``rectangle``, ``rounded`` (corners of radius ``corner_mm``) or ``ellipse``,
  inscribed in the plate's rectangle.
- ``crop="fit"``: the plate's rectangle is the foreground's bounding box plus ``margin_mm`` on
  each side (an ellipse: the smallest ellipse of the box's proportions holding every
  foreground pixel, plus ``margin_mm``); ``width_mm`` is the plate's X extent.
- ``crop="mask"`` with ``margin_mm``: the outline offset outward by ``margin_mm``, the margin at
  the relief's ground level (``width_mm`` stays the picture's width, as without a margin).
- ``rim_mm``, ``rim_height_mm``: the samples within ``rim_mm`` of the plate's outline rise to
  the plate's top plus ``rim_height_mm`` (by default ``depth_mm``).
"""

from __future__ import annotations

import math

import numpy as np

from graph.errors import InputDataError
from graph.types import Mesh

from ..regions import label4
from .solid import checked_heights, grid_solid, map_heights

STYLES = ("raised", "sunken")
PLATES = ("rectangle", "rounded", "ellipse")
CROPS = ("plate", "mask", "fit")


def rounded_rect_sdf(x, y, x0, x1, y0, y1, radius):
    """Signed distance (negative inside) to the rectangle [x0, x1] x [y0, y1] with corners
    rounded to ``radius`` (0: square corners)."""
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    hx, hy = 0.5 * (x1 - x0) - radius, 0.5 * (y1 - y0) - radius
    qx, qy = np.abs(x - cx) - hx, np.abs(y - cy) - hy
    out = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    return out + np.minimum(np.maximum(qx, qy), 0.0) - radius


def ellipse_sdf(x, y, cx, cy, a, b):
    """A signed distance to the ellipse of semi-axes a, b (exact on the outline; elsewhere the
    radial scale, which is all that placing the cut needs)."""
    return (np.hypot((x - cx) / a, (y - cy) / b) - 1.0) * min(a, b)


def _axis(lo_mm, hi_mm, spacing, n):
    """Sample positions across [lo_mm, hi_mm] on the picture's pixel centres ((i + 0.5) *
    spacing), plus a ring point at each end; the pixel index of each (-1 for the ring)."""
    # pixel centres at least 5% of a spacing inside the ends (no sliver next to the ring)
    first = math.ceil(lo_mm / spacing - 0.5 + 0.05)
    last = math.floor(hi_mm / spacing - 0.5 - 0.05)
    idx = np.arange(first, last + 1)
    pos = np.concatenate([[lo_mm], (idx + 0.5) * spacing, [hi_mm]])
    return pos, np.concatenate([[idx[0] if len(idx) else 0], idx,
                                [idx[-1] if len(idx) else 0]])


#: the plate's grid may hold this many times the picture's pixels (plus GRID_EXTRA samples)
GRID_FACTOR = 4
GRID_EXTRA = 1 << 20


def check_grid(width_mm: float, height_mm: float, spacing: float, pixels: int) -> None:
    """Refuse, before anything is allocated, a plate whose grid at the relief's ``spacing``
    would hold more than ``GRID_FACTOR`` times the picture's ``pixels`` (plus
    ``GRID_EXTRA``): a margin that leaves the relief a sliver of the plate (``crop: fit``),
    or one many times the relief's size (``crop: mask``)."""
    samples = (width_mm / spacing + 3) * (height_mm / spacing + 3)
    limit = GRID_FACTOR * pixels + GRID_EXTRA
    if not samples <= limit:
        raise InputDataError(f"the plate ({width_mm:.4g} x {height_mm:.4g} mm) at the relief's "
                             f"pixel spacing of {spacing:.3g} mm would be {samples:.3g} samples, "
                             f"more than {limit}: a smaller margin_mm (or a larger relief "
                             "within the plate) is needed", field="margin_mm")


def _sample(a, rows, cols, fill):
    """a[rows, cols] on the grid of the given pixel indices, ``fill`` outside the picture."""
    h, w = a.shape
    ri, ci = np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)
    out = a[np.ix_(ri, ci)]
    outside = ((rows < 0) | (rows >= h))[:, None] | ((cols < 0) | (cols >= w))[None, :]
    if np.any(outside):
        out = np.where(outside, fill, out)
    return out


def _fit_box(mask, plate, margin_mm, width_mm):
    """Spacing and plate rectangle (mm, picture coordinates: x right from the left edge, y up
    from the bottom edge) of ``crop: fit``."""
    h, w = mask.shape
    rows, cols = np.nonzero(mask)
    c0, c1 = cols.min(), cols.max() + 1  # pixel edges of the bounding box
    r0, r1 = rows.min(), rows.max() + 1
    bw, bh = c1 - c0, r1 - r0
    if plate == "ellipse":
        # the smallest ellipse of the box's proportions holding every foreground pixel's corners
        cx, cy = 0.5 * (c0 + c1), 0.5 * (r0 + r1)
        px = np.concatenate([cols, cols + 1, cols, cols + 1]) - cx
        py = np.concatenate([rows, rows, rows + 1, rows + 1]) - cy
        k = float(np.sqrt(((px / (0.5 * bw)) ** 2 + (py / (0.5 * bh)) ** 2).max()))
        half_w_px = k * 0.5 * bw
        spacing = (0.5 * width_mm - margin_mm) / half_w_px
        a = half_w_px * spacing + margin_mm
        b = k * 0.5 * bh * spacing + margin_mm
        x_c, y_c = cx * spacing, (h - cy) * spacing
        return spacing, (x_c - a, x_c + a, y_c - b, y_c + b)
    spacing = (width_mm - 2 * margin_mm) / bw
    return spacing, (c0 * spacing - margin_mm, c1 * spacing + margin_mm,
                     (h - r1) * spacing - margin_mm, (h - r0) * spacing + margin_mm)


def _outside_distance(mask_grid, spacing):
    """Distance (mm) from each grid pixel to the nearest foreground pixel centre."""
    from scipy import ndimage  # deferred: start-up of the command line

    if not mask_grid.any():
        return np.full(mask_grid.shape, np.inf)
    return ndimage.distance_transform_edt(~mask_grid) * spacing


def form_solid(height: np.ndarray, mask: np.ndarray | None = None, *, width_mm: float,
               depth_mm: float, base_mm: float, crop: str = "plate", simplify_mm: float = 0.0,
               style: str = "raised", groove_mm: float = 0.0, plate: str = "rectangle",
               corner_mm: float = 0.0, margin_mm: float = 0.0, rim_mm: float = 0.0,
               rim_height_mm: float | None = None, warn=None) -> Mesh:
    """Closed solid of a relief in one of the forms described in :mod:`nodes.mesh.forms`.

    Parameters are those of the mesh node; ``warn(message)`` receives what the caller should
    know (a corner radius cut down to fit, a crop that has no mask to fit). Raises
    :class:`graph.errors.InputDataError` for what only the data can refuse (a rim that covers
    the whole plate, an empty mask to fit).
    """
    warn = warn or (lambda message: None)
    for name, value, choices in (("style", style, STYLES), ("plate", plate, PLATES),
                                 ("crop", crop, CROPS)):
        if value not in choices:
            raise InputDataError(f"unknown {name} {value!r}", field=name)
    z = np.asarray(height, dtype=np.float64)
    has_mask = mask is not None
    if has_mask and np.shape(mask) == z.shape and not np.any(mask):
        if crop in ("mask", "fit"):
            raise InputDataError("the mask is empty: there is nothing to cut out or fit",
                                 field="mask")
        has_mask = False
    zmm, used, _ = checked_heights(z, mask if has_mask else None, width_mm, depth_mm,
                                   base_mm, "mask" if crop == "mask" and has_mask else "plate")
    h, w = zmm.shape
    fg = np.asarray(mask, bool) if has_mask else np.ones((h, w), bool)
    zin = np.where(fg, z, 0.0)
    ground = float(map_heights(np.append(zin[fg], 0.0), base_mm, depth_mm)[-1])
    if crop == "mask" and has_mask:
        zmm = np.where(fg, zmm, ground)
    top_level = base_mm + depth_mm if style == "sunken" else base_mm
    rim_top = top_level + (depth_mm if rim_height_mm is None else rim_height_mm)

    # the plate's rectangle in picture mm (x from the left edge, y up from the bottom edge)
    if crop == "fit":
        if not has_mask:
            warn("crop: fit without a mask: the whole picture is the plate")
            fit_mask = np.ones((h, w), bool)
        else:
            fit_mask = fg
        spacing, box = _fit_box(fit_mask, plate, margin_mm, width_mm)
    else:
        spacing = width_mm / w
        pad = margin_mm + 1.5 * spacing if crop == "mask" else 0.0
        box = (-pad, w * spacing + pad, -pad, h * spacing + pad)
    x0, x1, y0, y1 = box
    check_grid(x1 - x0, y1 - y0, spacing, h * w)
    xs, cols = _axis(x0, x1, spacing, w)
    ys_up, rows_up = _axis(y0, y1, spacing, h)
    ys, rows = ys_up[::-1], (h - 1 - rows_up)[::-1]  # rows top to bottom
    ring_r = np.zeros(len(ys), bool)
    ring_r[[0, -1]] = True
    ring_c = np.zeros(len(xs), bool)
    ring_c[[0, -1]] = True

    fill = ground
    if style == "sunken" and has_mask:
        fill = top_level
    zp = _sample(zmm, rows, cols, fill)
    objp = _sample(fg, rows, cols, not has_mask)  # the object's samples
    X, Y = np.meshgrid(xs, ys)

    # the footprint: a signed distance in mm, <= 0 inside
    if crop == "mask" and has_mask:
        # outside: distance to the object's pixel centres; inside: to the background's
        dist = np.where(objp, -_outside_distance(~objp, spacing), _outside_distance(objp, spacing))
        sdf = dist - np.where(objp, -0.5, 0.5) * spacing - margin_mm
        sdf[ring_r, :] = np.inf
        sdf[:, ring_c] = np.inf
    elif plate == "ellipse":
        sdf = ellipse_sdf(X, Y, 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (x1 - x0),
                          0.5 * (y1 - y0))
    else:
        radius = 0.0
        if plate == "rounded":
            radius = min(corner_mm, 0.5 * min(x1 - x0, y1 - y0))
            if radius < corner_mm:
                warn(f"corner_mm {corner_mm:g} is more than half the plate's smaller side: "
                     f"{radius:.4g} mm used")
        sdf = rounded_rect_sdf(X, Y, x0, x1, y0, y1, radius)
    inside = sdf <= 1e-7 * spacing  # ring points on a straight side are inside
    if not inside.any():
        raise InputDataError("the plate holds no sample", field="crop")

    # the heights: sunken background and groove, then the rim
    if style == "sunken" and has_mask:
        zp = np.where(objp, zp, top_level)
        if groove_mm > 0:
            near = _outside_distance(objp, spacing) - 0.5 * spacing <= groove_mm
            zp = np.where(~objp & near, ground, zp)
    if rim_mm > 0:
        rim = inside & (sdf > -rim_mm)
        if rim[inside].all():
            raise InputDataError(f"rim_mm {rim_mm:g} covers the whole plate", field="rim_mm")
        zp = np.where(rim, rim_top, zp)

    xs_out, ys_out = xs - x0, ys - y0
    if inside.all():
        return grid_solid(zp, inside, xs_out, ys_out, (0.5 * (x1 - x0), 0.5 * (y1 - y0)),
                          simplify_mm)
    labels = label4(inside)[0]
    return grid_solid(zp, inside, xs_out, ys_out, None, simplify_mm, labels=labels, sdf=sdf)
