"""Sun, Rosin, Martin and Langbein, "Bas-relief generation using adaptive histogram
equalization", IEEE Transactions on Visualization and Computer Graphics 15(4), 2009."""

from __future__ import annotations

import numpy as np

from graph.errors import ParamError
from graph.node import Float, In, Int, Out, declare

from .fields import MASK_IN, check_height, foreground, inner_slopes


def spline_weight(t):
    """The quadratic B-spline, the blending weight between window centres.

    ``b(t) = 3/4 - t^2`` for ``|t| < 1/2``, ``(3/2 - |t|)^2 / 2`` for ``1/2 <= |t| < 3/2``,
    0 beyond. It is C1 across centres, so the blended heights have no kinks along the window
    grid (shading would show them), and its integer shifts sum to 1.

    Parameters
    ----------
    t : float or array
        Distance from a window centre in centre spacings.

    Returns
    -------
    float64 array
        The weights, the shape of ``t``.

    Notes
    -----
    Not from Sun et al. 2009: contrast-limited AHE interpolates bilinearly; this project uses
    the smoother spline (README, "Classic bas-relief methods").
    """
    a = np.abs(np.asarray(t, np.float64))
    return np.where(a < 0.5, 0.75 - a * a, np.where(a < 1.5, 0.5 * (1.5 - a) ** 2, 0.0))


def _centres(n, sub):
    return np.arange(min(sub // 2, n - 1), n, sub)


#: longest the node may be expected to take (:func:`work_seconds`) on a 512 x 512 picture
#: before it is refused; a larger picture may take longer in proportion to its pixels
WORK_SECONDS = 30.0
# cost of one window histogram (Python and numpy call overhead) and of one array element it
# touches (window pixels, two passes over the bins, the blend), measured with margin on a
# 2-core machine under load: 157 to 557 us a window, 2.6 to 6.1 ns an element
WINDOW_SECONDS = 60e-6
ELEMENT_SECONDS = 6e-9


def work_seconds(shape, bins, window, levels, sub) -> float:
    """About how long :func:`equalize` takes on a picture of ``shape`` with these params (an
    upper estimate): every level's window histograms, each costing a fixed overhead plus its
    window's pixels, two passes over the ``bins`` and its blend of (3 ``sub``)^2 pixels."""
    H, W = shape
    centres = len(_centres(H, sub)) * len(_centres(W, sub))
    blend = min(H, 3 * sub + 1) * min(W, 3 * sub + 1)
    elements = 0
    for k in range(levels):
        side = 2 * ((window << k) // 2) + 1
        elements += centres * (min(H, side) * min(W, side) + 2 * bins + 3 * blend)
    return centres * levels * WINDOW_SECONDS + elements * ELEMENT_SECONDS


def work_limit(pixels: int) -> float:
    """The longest :func:`work_seconds` accepted for a picture of ``pixels``: 30 s up to
    512 x 512, proportionally more above."""
    return WORK_SECONDS * max(1.0, pixels / 512 ** 2)


def equalize(height, mask=None, bins=10000, window=32, levels=4, sub=16, clip=1.0,
             progress=None):
    """Gradient-weighted adaptive histogram equalisation of heights, Sun et al. 2009.

    For each scale k = 0 .. n-1 (n = ``levels``) square windows of side ``m_k = m0 2^k``
    (m0 = ``window``) are centred on a grid every l pixels (l = ``sub``). In each window:

    1. Histogram: the window's foreground heights fall into B bins (B = ``bins``) spanning the
       whole foreground's range; each pixel adds its slope ``|grad z|`` (between foreground
       pixels, plus 1e-3 of the mean slope so that flat windows still have a histogram). These
       gradient weights let shape features, not flat ground, claim output range.
    2. Clip: every bin is cut at K times the window's mean bin (K = ``clip``, mean bin = the
       window's total weight over B). The cut mass is not handed back to the other bins, so
       empty height intervals (gaps in depth) are squeezed out.
    3. Mapping: a height maps to its bin's cumulative share (its own bin included) of the
       clipped histogram. At a clipped bin the mapping's slope (the height-dependent scaling
       factor) is therefore K / c times that of a linear mapping of the whole range, c being
       the fraction of the window's weight left after clipping: the clip bounds it by K only
       where little was cut. A window whose heights fill few of the B bins still spreads them
       over the whole output range (measured on the ``scene`` sample at 256 px with B 10000,
       m0 32, K 1: the steepest bin of the median window is 76 times the linear slope).

    A pixel's value at scale k blends the mappings of the window centres around it with
    quadratic B-spline weights (:func:`spline_weight`, in centre spacings) times each window's
    total weight, so that a window of flat ground, whose mapping means little, yields to its
    neighbours. The n scales are averaged and the result is stretched to the input's range.

    Parameters
    ----------
    height : (H, W) array
        Heights in pixel units.
    mask : (H, W) bool array, optional
        Foreground; None = the whole picture.
    bins : int
        B, the number of histogram bins.
    window : int
        m0, the side in pixels of the smallest window (a window spans ``m_k + 1`` pixels, the
        centre and ``m_k / 2`` on each side).
    levels : int
        n, the number of window sizes m0, 2 m0, ..., 2^(n-1) m0.
    sub : int
        l, the spacing in pixels of the window centres.
    clip : float
        K, the clip limit in mean bins.
    progress : object with ``update(n)``, optional
        Told once per scale.

    Returns
    -------
    (H, W) float32 array
        The equalised heights on [0, R] (R the input's foreground range; the lowest and highest
        values land near 0 and R), 0 on the background.

    Notes
    -----
    Source: Sun et al. 2009, the three changes to adaptive histogram equalisation their abstract
    names: gradient weights in the histograms, a limit on the height-dependent scaling factors,
    and the average of the results over several neighbourhood sizes. The symbols B, m0, n, l and
    K are the paper's, as the seed paper quotes them for its Fig. comparison (B = 10000,
    m0 = 32, n = 4, l = 16, K = 1). Section and equation numbers are not given here: they have
    not been checked against the paper's full text. This project's choices: the B-spline blend
    in place of bilinear interpolation between window centres (no kinks along the grid, which
    shading shows), the window-mass weighting of that blend, the 1e-3 slope floor, and no
    redistribution of the clipped mass.

    References
    ----------
    .. [1] X. Sun, P. L. Rosin, R. R. Martin, F. C. Langbein, "Bas-relief generation using
       adaptive histogram equalization", IEEE Transactions on Visualization and Computer
       Graphics 15(4), 642-653, 2009.
    """
    z = np.asarray(height, np.float64)
    fg = foreground(z.shape, mask)
    H, W = z.shape
    lo, hi = float(z[fg].min()), float(z[fg].max())
    if hi <= lo:
        return np.zeros((H, W), np.float32)
    b = np.clip(((z - lo) / (hi - lo) * bins).astype(np.int64), 0, bins - 1)
    w = np.hypot(*inner_slopes(z, fg))  # the gradient weights of Sun et al.
    w = np.where(fg, w + 1e-3 * (w[fg].mean() + 1e-12), 0.0)
    cy, cx = _centres(H, sub), _centres(W, sub)
    reach = (3 * sub) // 2  # the spline weight vanishes 1.5 centre spacings away
    total = np.zeros((H, W))
    for k in range(levels):
        half = (window << k) // 2
        acc = np.zeros((H, W))
        wsum = np.zeros((H, W))
        for yc in cy:
            r0, r1 = max(0, yc - half), min(H, yc + half + 1)
            t0, t1 = max(0, yc - reach), min(H, yc + reach + 1)
            ty = spline_weight((np.arange(t0, t1) - yc) / sub)
            for xc in cx:
                c0, c1 = max(0, xc - half), min(W, xc + half + 1)
                win = fg[r0:r1, c0:c1]
                if not win.any():
                    continue
                hist = np.bincount(b[r0:r1, c0:c1][win], weights=w[r0:r1, c0:c1][win],
                                   minlength=bins)
                mass = hist.sum()
                hist = np.minimum(hist, clip * mass / bins)
                cdf = np.cumsum(hist)
                cdf /= cdf[-1]
                u0, u1 = max(0, xc - reach), min(W, xc + reach + 1)
                tx = spline_weight((np.arange(u0, u1) - xc) / sub)
                tw = (mass * ty)[:, None] * tx[None, :]
                acc[t0:t1, u0:u1] += tw * cdf[b[t0:t1, u0:u1]]
                wsum[t0:t1, u0:u1] += tw
        if progress is not None:
            progress.update(1)
        total += np.where(wsum > 0, acc / np.where(wsum > 0, wsum, 1.0), 0.0)
    out = np.where(fg, total / levels * (hi - lo), 0.0)
    return out.astype(np.float32)


@declare("equalize_height", version="1",
         inputs=[In("height", "height", doc="heights in pixel units"),
                 MASK_IN],
         outputs=[Out("height", "height", doc="equalised heights on about the input's range")],
         params=[Int("bins", 10000, "B: histogram bins over the foreground's range", ge=2,
                     le=100000),
                 Int("window", 32, "m0: side in pixels of the smallest window", ge=2, le=8192),
                 Int("levels", 4, "n: window sizes m0, 2 m0, ..., 2^(n-1) m0, averaged", ge=1,
                     le=8),
                 Int("sub", 16, "l: spacing in pixels of the window centres", ge=1, le=1024),
                 Float("clip", 1.0, "K: bins clipped at K times the mean bin", gt=0, le=1000)])
def equalize_height_node(height, mask, bins, window, levels, sub, clip, ctx):
    """Sun et al. 2009: gradient-weighted, clipped adaptive histogram equalisation of heights over
    several window sizes."""
    fg = foreground(height.shape, mask)
    check_height(height, fg)
    H, W = height.shape
    cost, limit = work_seconds(height.shape, bins, window, levels, sub), work_limit(H * W)
    if cost > limit:
        raise ParamError(f"bins {bins}, window {window}, levels {levels} and sub {sub} would "
                         f"take about {cost / 60:.1f} min on a {W} x {H} picture (the limit is "
                         f"{limit:.0f} s): raise sub, or lower levels, window or bins",
                         field="sub")
    with ctx.progress(levels, "equalize") as bar:
        return equalize(height, fg, bins, window, levels, sub, clip, progress=bar)
