"""Ji, Sun, Li and Wang, "Real-time bas-relief generation from depth-and-normal maps on GPU",
Computer Graphics Forum 33(5), 2014: a compressed depth base, the detail from the normal map."""

from __future__ import annotations

import numpy as np

from graph.errors import InputDataError
from graph.node import Choice, Float, In, Out, declare

from .fields import MASK_IN, check_height, foreground, height_gradient, masked_blur


def depth_normal(height, normals, mask=None, lam=1.0, scheme="II", ratio=0.1, sigma=4.0,
                 nz_min=0.2):
    """Two-scale bas-relief from a depth map and a normal map, after Ji et al. 2014.

    * Base (the level of depth): the depth smoothed by a Gaussian of ``sigma`` px inside the
      mask and compressed linearly, ``b = ratio G_sigma (z - min z)``.
    * Detail from the normals: the normal map's slopes ``g_n = -(nx, ny) / max(nz, nz_min)``
      minus their own Gaussian, ``d = g_n - G_sigma g_n``: the fine relief the base lacks, at
      full strength.
    * Scheme II (control over the level of detail): one screened Poisson solve,
      ``z = argmin sum |grad z - (grad b + d)|^2 + lambda^2 (z - b)^2`` with a zero boundary:
      lambda ties the relief to the base, and lambda = 0 integrates the base's slopes plus the
      detail.
    * Scheme I (freedom of appearance): ``z = b + D``, where D is the detail integrated on its
      own (free boundary, zero mean).

    Parameters
    ----------
    height : (H, W) array
        Depth as heights in pixel units.
    normals : (H, W, 3) array
        The normal map of the same view, (nx, ny, nz) with y up; all-zero = background.
    mask : (H, W) bool array, optional
        Foreground; None = the whole picture (pixels with zero normals are left out).
    lam : float
        lambda, the weight of the base in scheme II (unused by scheme I).
    scheme : {"I", "II"}
        The paper's two ways of adding the detail, as read here.
    ratio : float
        Linear compression of the base.
    sigma : float
        Gaussian width in pixels separating base and detail.
    nz_min : float
        nz is clamped to at least this in the normals' slopes (so slopes stay below about
        1 / nz_min).

    Returns
    -------
    (H, W) float32 array
        The relief's heights, 0 on the background.

    Notes
    -----
    Source: Ji et al. 2014, as its abstract lays the method out: the depth compressed into a
    base surface with a level of depth, local detail taken from the normal map by one of two
    schemes (one giving freedom of appearance, one control over the level of detail), the
    detail then added to the base. lambda and the scheme names are the paper's, as the seed
    paper quotes them for its Fig. comparison (d): scheme II, lambda = 1. The formulas above are
    this project's reading (README, "Classic bas-relief methods"); the paper's own base
    compression and detail extraction, and its section and equation numbers, have not been
    checked against its full text.

    References
    ----------
    .. [1] Z. Ji, X. Sun, S. Li, Y. Wang, "Real-time bas-relief generation from depth-and-normal
       maps on GPU", Computer Graphics Forum 33(5), 75-83, 2014.
    """
    from nodes.solve import screened_poisson

    z = np.asarray(height, np.float64)
    fg = foreground(z.shape, mask)
    n = np.asarray(normals, np.float64)
    fg = fg & (np.abs(n).sum(-1) > 0)
    if not fg.any():
        return np.zeros(z.shape, np.float32)
    lo = float(z[fg].min())
    base = ratio * masked_blur(np.where(fg, z - lo, 0.0), fg, sigma)
    nz = np.maximum(n[..., 2], nz_min)
    gn = np.stack([-n[..., 0] / nz, -n[..., 1] / nz], axis=-1)
    detail = gn - masked_blur(gn, fg, sigma)
    if scheme == "II":
        g = height_gradient(base, fg).astype(np.float64) + detail
        out = screened_poisson(g, fg, base, lam, "zero")
    else:
        out = base + screened_poisson(detail, fg, None, 0.0, "free")
    return np.where(fg, out, 0.0).astype(np.float32)


@declare("depth_normal_relief", version="1",
         inputs=[In("height", "height", doc="depth as heights in pixel units"),
                 In("normals", "normals", doc="normal map of the same view"),
                 MASK_IN],
         outputs=[Out("height", "height", doc="relief heights, 0 on the background")],
         params=[Float("lambda", 1.0, "scheme II: weight tying the relief to the base", ge=0,
                       le=100),
                 Choice("scheme", "II", ["I", "II"],
                        "II: one screened Poisson solve; I: detail integrated alone, added"),
                 Float("ratio", 0.1, "linear compression of the base (level of depth)", gt=0,
                       le=1),
                 Float("sigma", 4.0, "Gaussian width in pixels between base and detail", gt=0,
                       le=512),
                 Float("nz_min", 0.2, "nz clamp of the normals' gradient", gt=0, le=1)])
def depth_normal_relief_node(height, normals, mask, lambda_, scheme, ratio, sigma, nz_min, ctx):
    """Ji et al. 2014: a compressed, smoothed depth base with the fine detail of the normal map,
    scheme II by one screened Poisson solve."""
    fg = foreground(height.shape, mask)
    check_height(height, fg)
    if not np.isfinite(normals[fg]).all():
        raise InputDataError("the normals have non-finite values on the foreground",
                             field="normals")
    return depth_normal(height, normals, fg, lambda_, scheme, ratio, sigma, nz_min)
