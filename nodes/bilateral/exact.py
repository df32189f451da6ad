"""The exact sums of the bilateral filter's definition at given pixels.

    S(p) = sum_q N(q) G(p - q) exp(-|N(p) - N(q)|^2 / 2 sigma_s^2)

over the foreground pixels q of the window ``|p - q|_inf <= r`` clipped at the border
(docs/nodes.md), in float64, with G the float32 taps of ``nodes.blur.taps`` (the series' own
Gaussian). They are the filter's ``direct`` method, and recompute the pixels whose error bound
the series cannot guarantee (``evaluate``). A few windows, up to ``FEW_TERMS`` terms in all,
are summed with numpy, which costs about what loading the compiled kernel does in a new
process; more go to ``kernels.exact_kernel``, the pixels in parallel. Both give the same sums
up to float64 rounding. A request whose terms would take longer than ``WORK_SECONDS`` (per
512 x 512 pixels of the filtered region) is refused before any sum (:class:`TooCostly`).
"""

from __future__ import annotations

import numpy as np

from graph.errors import ParamError

from ..blur import taps
from .kernels import exact_kernel

#: The exact sums of a few windows are made with numpy: up to this many terms in all (the
#: pixels times the window's (2r+1)^2), about what loading the compiled kernel costs in a new
#: process once numba's threads are started.
FEW_TERMS = 300_000


def _direct_sums_few(unit, fg, g, r, inv2s2, pixels):
    """Exact sums of the definition at a few flat pixel indices, one window at a time, with
    numpy (the arguments of :func:`exact_kernel`: ``unit`` channel-first, ``g`` the float64
    taps of radius ``r``, ``inv2s2`` = 1 / (2 sigma_s^2))."""
    h, w = fg.shape
    out = np.zeros((pixels.size, 3), np.float64)
    for t, flat in enumerate(pixels):
        i, j = divmod(int(flat), w)
        i0, i1, j0, j1 = max(0, i - r), min(h, i + r + 1), max(0, j - r), min(w, j + r + 1)
        q = unit[:, i0:i1, j0:j1].astype(np.float64)
        d2 = ((q - unit[:, i, j, None, None].astype(np.float64)) ** 2).sum(axis=0)
        wt = np.outer(g[i0 - i + r:i1 - i + r], g[j0 - j + r:j1 - j + r]) * np.exp(-d2 * inv2s2)
        wt[~fg[i0:i1, j0:j1]] = 0.0
        out[t] = np.tensordot(q, wt, axes=([1, 2], [0, 1]))
    return out


#: longest the exact sums of one filter pass may be expected to take on 512 x 512 pixels;
#: a larger region may take longer in proportion
WORK_SECONDS = 30.0
#: time of one term of the compiled sums, with margin: 3.4 ns was measured on two threads of a
#: 2-core machine (a 512 px picture, its whole window, in 118 s)
TERM_SECONDS = 7e-9


class TooCostly(ParamError):
    """Exact sums that would take minutes: the spatial window against a range sigma too narrow
    for the series (or the ``direct`` method). ``field`` names the spatial sigma; a caller whose
    param has another name sets it."""


def check_cost(shape, count: int, r: int, sigma_c: float, sigma_s: float) -> None:
    """Raise :class:`TooCostly` when ``count`` exact sums over windows of radius ``r`` (clipped
    to a region of ``shape``) would take longer than the limit."""
    h, w = shape
    terms = count * min(2 * r + 1, h) * min(2 * r + 1, w)
    seconds = terms * TERM_SECONDS
    limit = WORK_SECONDS * max(1.0, h * w / 512 ** 2)
    if seconds > limit:
        raise TooCostly(f"a spatial sigma of {sigma_c:g} px with a range sigma of {sigma_s:g} "
                        f"needs the exact sum over {terms:.2g} terms on a {w} x {h} region, "
                        f"about {seconds / 60:.0f} min (the limit is {limit:.0f} s): lower the "
                        "spatial sigma or raise the range sigma", field="sigma_c")


def _kernel(sigma_c: float) -> tuple[np.ndarray, int]:
    """The whole truncated Gaussian (2r + 1 float32 taps) of ``nodes.blur.taps``, and r."""
    half, r = taps(sigma_c)
    return np.concatenate([half[:0:-1], half]), r


def direct_sums(unit, fg, sigma_c, sigma_s, pixels):
    """Exact sums of the definition at the given flat pixel indices ``pixels`` of the unit
    normals ``unit`` (channel-first, 3 x H x W float32; ``vectors.foreground``) and their
    foreground ``fg``: a (pixels, 3) float64 array, made with numpy up to ``FEW_TERMS`` terms,
    else by the compiled kernel, in parallel."""
    g, r = _kernel(sigma_c)
    check_cost(fg.shape, pixels.size, r, sigma_c, sigma_s)
    g = g.astype(np.float64)
    inv2s2 = 1.0 / (2.0 * sigma_s ** 2)
    if pixels.size * (2 * r + 1) ** 2 <= FEW_TERMS:
        return _direct_sums_few(unit, fg, g, r, inv2s2, pixels)
    out = np.zeros((pixels.size, 3), np.float64)
    exact_kernel(np.ascontiguousarray(unit, dtype=np.float32), np.ascontiguousarray(fg), g, r,
                 inv2s2, pixels.astype(np.int64), out)
    return out
