"""Height-field plumbing shared by the classic methods: a height's gradient in the solve's
convention, a final linear rescale to a printed depth, and a blur that stays inside a mask."""

from __future__ import annotations

import numpy as np

from graph.errors import InputDataError
from graph.node import Float, In, Out, declare


# the optional mask input that every classic node takes
MASK_IN = In("mask", "mask", optional=True, doc="foreground; absent = the whole image")
GRADIENT_IN = In("gradient", "gradient", doc="(dz/dx, dz/dy) of the height")


def foreground(shape, mask) -> np.ndarray:
    """The mask as a bool array, or the whole picture when there is none."""
    return np.ones(shape[:2], bool) if mask is None else np.asarray(mask, bool)


def check_height(height, fg, field="height"):
    """A user error unless the foreground holds some pixels and only finite heights."""
    if not fg.any():
        raise InputDataError("the mask has no foreground pixels", field="mask")
    if not np.isfinite(np.asarray(height)[fg]).all():
        raise InputDataError("the height has non-finite values on the foreground", field=field)


def check_gradient(gradient, mask):
    """The foreground of a gradient input; a user error where it holds non-finite values."""
    fg = foreground(gradient.shape, mask)
    if not np.isfinite(np.asarray(gradient)[fg]).all():
        raise InputDataError("the gradient has non-finite values on the foreground",
                             field="gradient")
    return fg


def gradient_parts(gradient, mask):
    """``(g, fg, mag)``: the gradient as an array (float32 kept, anything else float64), its
    foreground and the magnitude of each vector, as the gradient-domain methods start."""
    g = np.asarray(gradient)
    if g.dtype != np.float32:
        g = g.astype(np.float64)
    return g, foreground(g.shape, mask), np.sqrt(g[..., 0] ** 2 + g[..., 1] ** 2)


def masked_blur(values, fg, sigma):
    """Gaussian of ``sigma`` px over the foreground only: ``G_sigma v`` in the classic methods.

    ``(G * (fg v)) / (G * fg)`` on the foreground, 0 on the background, so background values
    never leak in and the mean near the silhouette is that of the foreground alone. The kernel
    is clipped to the picture (:mod:`nodes.filters`, zero outside).

    Parameters
    ----------
    values : (H, W) or (H, W, C) array
        float32 is blurred in float32, anything else in float64.
    fg : (H, W) bool array
        The foreground.
    sigma : float
        Standard deviation in pixels; ``sigma <= 0`` returns the masked values.

    Returns
    -------
    array of the shape of ``values``
        The normalised blur, 0 on the background.

    Notes
    -----
    The coarse part of Kerber's unsharp masking, the bands of the Weyrich weighting and the base
    and detail split of the Ji et al. reading all use it; the normalisation by the blurred mask
    is this project's way of keeping a blur inside a silhouette, not a paper's formula.
    """
    from ..filters import gaussian

    v = np.asarray(values)
    if v.dtype != np.float32:  # float32 maps are blurred in float32, anything else in float64
        v = v.astype(np.float64)
    if sigma <= 0:
        return np.where(fg[..., None] if v.ndim == 3 else fg, v, 0.0)
    w = gaussian(fg.astype(v.dtype), sigma, mode="constant")
    wd = np.where(w > 1e-12, w, 1.0)
    if v.ndim == 2:
        out = gaussian(np.where(fg, v, 0.0), sigma, mode="constant") / wd
        return np.where(fg, out, 0.0)
    out = np.empty_like(v)
    for c in range(v.shape[2]):
        out[..., c] = gaussian(np.where(fg, v[..., c], 0.0), sigma, mode="constant") / wd
    return np.where(fg[..., None], out, 0.0)


def inner_slopes(z, fg):
    """Slopes (dz/dx, dz/dy) measured between foreground pixels only, y up.

    Central differences where both neighbours along an axis are foreground, one-sided where one
    of them is background, 0 where both are: the surface's own slope, without the step down to
    the background at a silhouette (compare :func:`height_gradient`, which keeps that step).

    Parameters
    ----------
    z : (H, W) array
        Heights.
    fg : (H, W) bool array
        The foreground.

    Returns
    -------
    (gx, gy) : two (H, W) float64 arrays
        gx toward the next column, gy toward the row above.

    Notes
    -----
    ``|(gx, gy)|`` is the gradient weight of each pixel in Sun et al. 2009's histograms
    (:func:`nodes.classic.sun.equalize`); the relief metrics build their normals from it.
    """
    z = np.asarray(z, np.float64)
    H, W = z.shape
    zz = np.where(fg, z, 0.0)
    out = []
    for axis in (1, 0):
        n = z.shape[axis]
        der = np.zeros((H, W))
        if n > 1:
            sa = (slice(None), slice(0, n - 1)) if axis == 1 else (slice(0, n - 1), slice(None))
            sb = (slice(None), slice(1, n)) if axis == 1 else (slice(1, n), slice(None))
            both = fg[sa] & fg[sb]
            d = np.where(both, zz[sb] - zz[sa], 0.0)
            acc = np.zeros((H, W))
            cnt = np.zeros((H, W))
            acc[sa] += d
            cnt[sa] += both
            acc[sb] += d
            cnt[sb] += both
            der = np.where(cnt > 0, acc / np.maximum(cnt, 1), 0.0)
        out.append(der if axis == 1 else -der)  # rows grow downward, y grows upward
    return out[0], out[1]


def height_gradient(height, mask=None):
    """Gradient g = (dz/dx, dz/dy) of a height field, x right and y up (docs/conventions.md).

    Each sample is the mean of the pixel's two edge differences along its axis,
    ``gx = ((z[i, j+1] - z[i, j]) + (z[i, j] - z[i, j-1])) / 2`` and likewise ``gy`` with the
    row above as +y, where a neighbour on the background or outside the picture counts as
    z = 0: the zero boundary of ``solve``. So the step from a silhouette down to the background
    appears in the gradient (as the large samples that Weyrich et al. 2007 and Kerber 2007 treat
    as occluding contours), and ``solve`` (lambda 0, boundary zero), which samples an edge as
    the mean of its two pixels, gives a height that vanishes at the silhouette back to second
    order in the pixel spacing. A step at the silhouette is spread over about two pixels by that
    round trip (README, "Choices").

    Parameters
    ----------
    height : (H, W) array
        Heights in pixel units.
    mask : (H, W) bool array, optional
        Foreground; None = the whole picture.

    Returns
    -------
    (H, W, 2) float32 array
        (gx, gy); (0, 0) on the background.

    Notes
    -----
    The gradient-domain methods (Weyrich et al. 2007, Kerber 2007) start from the height's
    gradient; this sampling of it is this project's, chosen to match ``solve``'s edges, not a
    paper's formula.
    """
    z = np.asarray(height)
    if z.dtype != np.float32:
        z = z.astype(np.float64)
    fg = foreground(z.shape, mask)
    zp = np.pad(np.where(fg, z, 0.0), 1)
    gx = 0.5 * (zp[1:-1, 2:] - zp[1:-1, :-2])
    gy = 0.5 * (zp[:-2, 1:-1] - zp[2:, 1:-1])
    g = np.stack([gx, gy], axis=-1)
    g[~fg] = 0.0
    return g.astype(np.float32, copy=False)


def rescale(height, mask=None, depth=1.0):
    """The foreground's heights mapped linearly onto [0, depth]; background 0.

    ``z' = (z - min z) depth / (max z - min z)`` over the foreground, computed in float64 so
    that the highest point lands on exactly ``depth``. A flat foreground becomes 0.

    Parameters
    ----------
    height : (H, W) array
        Heights.
    mask : (H, W) bool array, optional
        Foreground; None = the whole picture.
    depth : float
        The printed depth in pixel units.

    Returns
    -------
    (H, W) float32 array
        Foreground on [0, depth], background 0.

    Notes
    -----
    Not a formula of one paper: the classic methods reach the printed depth by a final linear
    scaling (the seed paper's related work names linear rescaling as part of Kerber et al.'s
    pipeline), so the range is set by the depth and the shape by the method. One node for all
    methods puts them at one depth in ``graphs/compare.yaml``.
    """
    z = np.asarray(height)
    fg = foreground(z.shape, mask)
    lo, hi = fg_range(z, fg)
    if not hi > lo:
        return np.zeros(z.shape, np.float32)
    # in float64, so that the highest point lands on exactly ``depth``
    out = np.where(fg, (z.astype(np.float64) - lo) * (float(depth) / (hi - lo)), 0.0)
    return out.astype(np.float32, copy=False)


def fg_range(z, fg) -> tuple[float, float]:
    """The lowest and highest value over the (non-empty) foreground."""
    v = z[fg]
    return float(v.min()), float(v.max())


@declare("height_to_gradient", version="1",
         inputs=[In("height", "height", doc="heights in pixel units"), MASK_IN],
         outputs=[Out("gradient", "gradient",
                      doc="(gx, gy) = (dz/dx, dz/dy), 0 on the background")])
def height_to_gradient_node(height, mask, ctx):
    """Gradient (dz/dx, dz/dy) of a height field, sampled as solve's edges expect, with the step to
    the zero background at the silhouette."""
    fg = foreground(height.shape, mask)
    check_height(height, fg)
    return height_gradient(height, fg)


@declare("rescale_height", version="1",
         inputs=[In("height", "height", doc="heights in pixel units"),
                 MASK_IN],
         outputs=[Out("height", "height", doc="foreground on [0, depth], background 0")],
         params=[Float("depth", 20.0, "printed depth of the relief in pixel units", gt=0,
                       le=1e5)])
def rescale_height_node(height, mask, depth, ctx):
    """The foreground mapped linearly onto [0, depth]; every classic baseline ends with this."""
    fg = foreground(height.shape, mask)
    check_height(height, fg)
    return rescale(height, fg, depth)
