"""The choice of the bilateral filter's series degree, by what each choice costs.

A series of degree K costs (K+2)^2 blurs (two passes of 2r+1 taps a pixel each, r the window
radius) and the exact sums, (2r+1)^2 terms each, of the pixels its error bound flags
(``evaluate``); a shorter series flags more pixels. So the filter takes

- past ``MAX_DEGREE`` (narrow range kernels): the exact sum everywhere;
- by default, the series of ``series.SERIES_TOL`` (K = 5 at sigma_s 0.9), which flags few
  pixels at every window;
- for windows of radius up to ``SMALL_WINDOW``: the shorter series of
  ``SERIES_TOL_SMALL_WINDOW`` (K = 4), as a flagged pixel's exact sum is cheap there;
- for larger windows, with the method ``auto``: the shorter series where
  :func:`short_series_pays` predicts it cheaper, from the pixels it flags on the picture shrunk
  ``PREDICT_SCALE`` times.

A wrong guess costs time only, never accuracy: every pixel keeps its bound.
"""

from __future__ import annotations

import numpy as np

from ..blur import radius
from .evaluate import series_filter
from .series import series_degree
from .vectors import is_foreground

#: Largest series degree used before switching to the direct sum ((MAX_DEGREE+2)^2 blurs).
MAX_DEGREE = 10


#: Windows of radius ceil(3 sigma_c) (``nodes.blur.radius``) up to SMALL_WINDOW use the
#: shorter series of SERIES_TOL_SMALL_WINDOW (K = 4 at sigma_s 0.9): there an exact
#: recomputation costs at most 49^2 terms per flagged pixel, cheaper than the 13 blurs it saves.
SMALL_WINDOW = 24
SERIES_TOL_SMALL_WINDOW = 1e-3


def degree_for(sigma_s, sigma_c):
    """(K, coefficients, error) of ``series.series_degree`` planned for a filter of range sigma
    ``sigma_s`` and spatial sigma ``sigma_c``: a shorter series for small windows, where the
    exact recomputation of flagged pixels is cheap (module docstring)."""
    small = radius(sigma_c) <= SMALL_WINDOW
    return series_degree(sigma_s, SERIES_TOL_SMALL_WINDOW if small else None)


#: The shorter series for a large window is tried on the picture shrunk this many times (and
#: sigma_c with it), where its pixels to recompute are counted ...
PREDICT_SCALE = 4
#: ... and that count, times PREDICT_SCALE^2, times this margin (the shrunk picture showed 1 to
#: 10 times fewer of them than the full one on the shared maps and renders, most often 2), is
#: the prediction for the full picture.
PREDICT_MARGIN = 3.0
#: Seconds of one term of an exact sum over seconds of one tap of one pixel of a blur (measured
#: with nodes/blur.py's passes at sigma_c 15: about 100).
EXACT_OVER_BLUR = 107.0
#: The shorter series is taken only where it is predicted to recompute at most this many
#: pixels (a wrong guess costs time only; this bounds how much).
FEW_PIXELS = 2000


def short_series_pays(unit, fg, sigma_c, short, k_long) -> bool:
    """Whether the shorter series (``short`` = (K, coefficients, error)) is cheaper than the
    degree ``k_long`` for the channel-first unit normals ``unit`` and their foreground ``fg``
    (``vectors.foreground``) at spatial sigma ``sigma_c``: it saves (k_long+2)^2 - (K+2)^2
    blurs but recomputes more pixels exactly, (2r+1)^2 terms each. Their number is predicted
    from a pass at 1/``PREDICT_SCALE`` of the size (about 1/50 of the work); a wrong guess
    costs time, never accuracy (every pixel keeps its bound). The prediction must also stay within
    ``FEW_PIXELS``."""
    import cv2

    f = PREDICT_SCALE
    h, w = fg.shape
    if min(h, w) < 16 * f or sigma_c < f:
        return False  # too small to tell; the longer series is cheap here anyway
    size = (w // f, h // f)
    small_fg = cv2.resize(fg.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5
    small = np.stack([cv2.resize(c, size, interpolation=cv2.INTER_AREA) for c in unit])
    length = np.sqrt(np.einsum("jhw,jhw->hw", small, small))
    small_fg &= is_foreground(length)
    np.divide(small, length, out=small, where=small_fg)
    small[:, ~small_fg] = 0.0
    if not small_fg.any():
        return False
    _, flagged = series_filter(small, small_fg, sigma_c / f, short[1], short[2])
    predicted = flagged.size * f * f * PREDICT_MARGIN
    r = radius(sigma_c)
    saved = ((k_long + 2) ** 2 - (short[0] + 2) ** 2) * h * w * (2 * r + 1)
    return predicted <= FEW_PIXELS and predicted * (2 * r + 1) ** 2 * EXACT_OVER_BLUR < saved
