"""A Lambert preview of a height field, for people to look at before printing or carving.

Light direction in the axes of docs/conventions.md (x right, y up, z toward the viewer): the
azimuth is measured in degrees CLOCKWISE FROM +y (from the top of the picture, "north", as in
map hill-shading), the elevation in degrees above the picture plane::

    L = (cos(el) sin(az), cos(el) cos(az), sin(el))

so the default azimuth 315 with elevation 45 lights the relief from the top-left. The surface
normal is n = normalize(-e dz/dx, -e dz/dy, 1) with e the exaggeration (docs/conventions.md, the
relation of heights and normals, with the heights scaled by e), and the brightness is the Lambert
term max(0, n . L).

The shading runs as one compiled per-pixel kernel (numba through :mod:`nodes.jit`, loaded only
when the node runs) that evaluates the numpy formula (``numpy.gradient`` slopes of the heights
with NaN as 0, then the Lambert term, in float64) in the same order: identical results, in one
pass over the pixels (the studio redraws it after every change).
"""

from __future__ import annotations

import math

import numpy as np

from graph.node import Float, In, Out, declare

from .jit import njit, prange


def light_direction(azimuth: float = 315.0, elevation: float = 45.0) -> np.ndarray:
    """Unit vector toward the light (x right, y up, z toward the viewer); azimuth clockwise
    from +y, elevation above the picture plane, both in degrees."""
    az, el = np.deg2rad(azimuth), np.deg2rad(elevation)
    return np.array([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])


def lambert_shade(height: np.ndarray, azimuth: float = 315.0, elevation: float = 45.0,
                  exaggeration: float = 1.0) -> np.ndarray:
    """Lambert shading max(0, n . L) of a height field (pixel units), H x W float32 in [0, 1].

    Parameters
    ----------
    height : (H, W) array
        Heights in pixel units; non-finite values are shaded as 0.
    azimuth, elevation : float
        Light direction in degrees, see :func:`light_direction`.
    exaggeration : float
        Factor on the heights before shading (0 gives a flat, evenly lit picture).
    """
    z = np.ascontiguousarray(height, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"height must be (H, W), got shape {z.shape}")
    lx, ly, lz = (float(c) for c in light_direction(azimuth, elevation))
    out = np.empty(z.shape, np.float32)
    _lambert(z, float(exaggeration), lx, ly, lz, out)
    return out


@njit(cache=True, inline="always")
def _finite(v):
    """numpy.nan_to_num of one value: NaN = 0, +-inf = the largest finite float64."""
    if v != v:
        return 0.0
    if v == np.inf:
        return 1.7976931348623157e308
    if v == -np.inf:
        return -1.7976931348623157e308
    return v


@njit(cache=True, inline="always")
def _slope(z, i, j, di, dj, n):
    """numpy.gradient of z along one axis at (i, j): central inside, one-sided at the ends
    (``n`` points along the axis; 0 when n = 1)."""
    k = i if di else j
    if n < 2:
        return 0.0
    if k == 0:
        return _finite(z[i + di, j + dj]) - _finite(z[i, j])
    if k == n - 1:
        return _finite(z[i, j]) - _finite(z[i - di, j - dj])
    return (_finite(z[i + di, j + dj]) - _finite(z[i - di, j - dj])) / 2.0


@njit(cache=True)  # one thread: a short pass; parallel=True compiles 2-3x longer
def _lambert(z, e, lx, ly, lz, out):
    """out = clip((-gx lx - gy ly + lz) / sqrt(gx^2 + gy^2 + 1), 0, 1) with (gx, gy) = e times
    the central-difference slopes (``numpy.gradient``: one-sided at the borders, y up so
    dz/dy = -dz/drow) of the heights with NaN as 0, in float64 as the formula reads in numpy."""
    h, w = z.shape
    for i in prange(h):
        for j in range(w):
            gx = _slope(z, i, j, 0, 1, w) * e
            gy = -_slope(z, i, j, 1, 0, h) * e
            s = (-gx * lx - gy * ly + lz) / math.sqrt(gx * gx + gy * gy + 1.0)
            if s < 0.0:
                s = 0.0
            elif s > 1.0:
                s = 1.0
            out[i, j] = s


@declare("shade", version="1",
         inputs=[In("height", "height", doc="relief heights in pixel units")],
         outputs=[Out("image", "image", doc="grey Lambert shading in [0, 1]")],
         params=[Float("azimuth", 315.0, "light azimuth in degrees, clockwise from up (+y); "
                       "315 = top-left", ge=-360, le=360),
                 Float("elevation", 45.0, "light elevation above the picture plane in degrees",
                       ge=0, le=90),
                 Float("exaggeration", 1.0, "factor on the heights before shading", ge=0,
                       le=1e4)])
def shade_node(height, azimuth, elevation, exaggeration, ctx):
    """Lambert preview of the relief, for people to look at."""
    return lambert_shade(height, azimuth, elevation, exaggeration)
