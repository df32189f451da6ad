"""The bilateral filter of a normal image (docs/nodes.md), and the decomposition into layers.

:func:`bilateral_filter` crops the picture to the foreground's bounding box grown by the window
radius (everything outside is background and contributes nothing), chooses the method and the
series degree (``cost``), evaluates the series with its error bound (``evaluate``) and
recomputes the pixels it flags with the exact sums (``exact``). :func:`bilateral_split` is the
paper's decomposition D = N (-) N_S, equation (nfilter).
"""

from __future__ import annotations

import functools

import numpy as np

from ..blur import radius
from ..normal_algebra import ominus
from .cost import MAX_DEGREE, SERIES_TOL_SMALL_WINDOW, degree_for, short_series_pays
from .evaluate import series_filter
from .exact import TooCostly, direct_sums
from .schedule import by_rows
from .series import series_degree
from .vectors import lengths, normalise_result


def bilateral_filter(normals: np.ndarray, sigma_c: float = 3.0, sigma_s: float = 0.9,
                     method: str = "auto", progress=None) -> np.ndarray:
    """Bilateral filter of a normal image, N_Sigma in section 4.1 of the paper (the equation
    before equation (nfilter)), as docs/nodes.md defines it.

    Parameters
    ----------
    normals : (H, W, 3) array
        Unit normals, background = zero vector (renormalised internally).
    sigma_c : float
        Spatial (closeness) sigma in pixels; window ``|p-q|_inf <= ceil(3 sigma_c)``
        (``nodes.blur.radius``).
    sigma_s : float
        Range (similarity) sigma on the Euclidean distance between unit normals.
    method : {"auto", "series", "direct"}
        ``series``: the polynomial expansion into separable blurs (``series``, ``evaluate``);
        ``direct``: the exact sum (slow for large sigma_c); ``auto``: series unless
        sigma_s is so small that the series would need more than ``MAX_DEGREE``.
    progress : object with ``update(n)``, optional

    Returns
    -------
    (H, W, 3) float32
        Filtered unit normals; background stays zero.
    """
    if sigma_c <= 0 or sigma_s <= 0:
        raise ValueError("sigma_c and sigma_s must be positive")
    if method not in ("auto", "series", "direct"):
        raise ValueError(f"unknown method {method!r}")
    n = np.asarray(normals, dtype=np.float32)
    length = np.empty(n.shape[:2], np.float32)
    fg = np.empty(n.shape[:2], bool)
    by_rows(n.shape[0], functools.partial(lengths, n, length, fg))
    out = np.zeros(fg.shape + (3,), np.float32)
    if not fg.any():
        return out
    # everything outside the foreground's bounding box (grown by the window radius) is
    # background and contributes nothing: filter that crop only
    r = radius(sigma_c)
    h, w = fg.shape
    rows, cols = np.flatnonzero(fg.any(axis=1)), np.flatnonzero(fg.any(axis=0))
    y0, y1 = max(0, rows[0] - r), min(h, rows[-1] + r + 1)
    x0, x1 = max(0, cols[0] - r), min(w, cols[-1] + r + 1)
    unit = np.zeros((3, y1 - y0, x1 - x0), np.float32)  # ``vectors.foreground`` of the crop
    fg_crop = np.ascontiguousarray(fg[y0:y1, x0:x1])

    def units(r0, r1):
        for j in range(3):
            np.divide(n[y0 + r0:y0 + r1, x0:x1, j], length[y0 + r0:y0 + r1, x0:x1],
                      out=unit[j, r0:r1], where=fg_crop[r0:r1])

    by_rows(y1 - y0, units)
    _filter(unit, fg_crop, sigma_c, sigma_s, method, progress, out[y0:y1, x0:x1])
    return out


def _filter(unit, fg, sigma_c, sigma_s, method, progress, out=None):
    """The filter of channel-first unit normals ``unit`` and their foreground ``fg``
    (``vectors.foreground``), into ``out`` (H x W x 3, zero) if given; returns it."""
    k, coeffs, err = degree_for(sigma_s, sigma_c)
    if method == "direct" or (method == "auto" and k > MAX_DEGREE):
        pixels = np.flatnonzero(fg.ravel())
        acc = np.zeros((3, fg.size), np.float32)
        acc[:, pixels] = direct_sums(unit, fg, sigma_c, sigma_s, pixels).T
        if progress is not None:  # the direct sums are the pass's one step
            progress.update(1)
        return normalise_result(acc, unit, fg, out)
    short = series_degree(sigma_s, SERIES_TOL_SMALL_WINDOW)
    if short[0] < k and method == "auto" and short_series_pays(unit, fg, sigma_c, short, k):
        k, coeffs, err = short
    acc, flagged = series_filter(unit, fg, sigma_c, coeffs, err, progress)
    if flagged.size:
        acc[:, flagged] = direct_sums(unit, fg, sigma_c, sigma_s, flagged).T
    return normalise_result(acc, unit, fg, out)


def bilateral_split(normals: np.ndarray, sigma_c: float = 3.0, sigma_s: float = 0.9,
                    pre_sigma_c: float = 0.0, pre_sigma_s: float = 0.9, method: str = "auto",
                    progress=None):
    """Decomposition filter D = N (-) N_Sigma, equation (nfilter) of the paper.

    With ``pre_sigma_c > 0`` the input is first denoised, N = N_{sigma_c', sigma_s'}, as the
    paper suggests after equation (ominus). Returns ``(base, detail)``.
    """
    src = np.asarray(normals, dtype=np.float32)
    if pre_sigma_c > 0:
        try:
            src = bilateral_filter(src, pre_sigma_c, pre_sigma_s, method, progress)
        except TooCostly as exc:
            exc.field = "pre_sigma_c"
            raise
    base = bilateral_filter(src, sigma_c, sigma_s, method, progress)
    return base, ominus(src, base)
