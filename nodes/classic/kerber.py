"""Kerber, "Digital Art of Bas-Relief Sculpting", Master's thesis, Universitaet des Saarlandes,
2007 (refined in Kerber et al., "Feature sensitive bas relief generation", SMI 2009): unsharp
masking of the height's gradient."""

from __future__ import annotations

import numpy as np

from graph.node import Float, In, Out, declare

from .fields import GRADIENT_IN, MASK_IN, check_gradient, gradient_parts, masked_blur


def unsharp(gradient, mask=None, threshold=5.0, sigma=4.0, boost=3.0):
    """Unsharp masking of a height's gradient, after Kerber 2007.

    Three steps, in this order:

    1. Outliers: every sample with ``|g| > threshold`` (a depth discontinuity) is set to 0.
    2. A coarse/fine split of the result g_t: ``C = G_sigma g_t``, a Gaussian of ``sigma`` px
       normalised inside the mask (the zeroed outliers take part as zeros), and
       ``F = g_t - C``.
    3. The fine part boosted, ``g' = C + boost F`` (``boost`` 1 gives g_t back). At an
       outlier g_t = 0, so ``g' = (1 - boost) C`` there: with ``boost`` > 1 a removed
       discontinuity carries a slope against the local coarse one.

    The relief follows by ``solve`` and ``rescale_height``: at one printed depth the fine
    features keep about ``boost`` times more of it than under a plain linear compression.

    Parameters
    ----------
    gradient : (H, W, 2) array
        g = (dz/dx, dz/dy), e.g. from :func:`nodes.classic.fields.height_gradient`.
    mask : (H, W) bool array, optional
        Foreground; None = the whole picture.
    threshold : float
        Outlier threshold: slopes above it are discontinuities.
    sigma : float
        Width in pixels of the Gaussian that defines the coarse part.
    boost : float
        Gain of the fine part.

    Returns
    -------
    (H, W, 2) float32 array
        The processed gradient, 0 on the background.

    Notes
    -----
    Source: Kerber's 2007 thesis, the gradient-domain method (its abstract: partial derivatives
    compressed by an attenuation function, small details boosted, then recombined), as the
    seed paper's Fig. comparison (b) uses it with default settings. This function does the
    outlier removal and the unsharp masking only; the thesis's non-linear attenuation of the
    magnitudes (the seed paper's related work credits Kerber 2007 with a non-linear rescaling
    of the gradient) is not part of it, and the split uses a plain Gaussian. Chapter, symbol and
    equation numbers are not given here: they have not been checked against the full text;
    ``threshold``, ``sigma`` and ``boost`` are this module's names.

    References
    ----------
    .. [1] J. Kerber, "Digital Art of Bas-Relief Sculpting", Master's thesis, Universitaet des
       Saarlandes, 2007.
    .. [2] J. Kerber, A. Tevs, A. Belyaev, R. Zayer, H.-P. Seidel, "Feature sensitive bas relief
       generation", IEEE SMI 2009.
    """
    g, fg, mag = gradient_parts(gradient, mask)
    g = np.where((fg & (mag <= threshold))[..., None], g, 0.0)
    coarse = masked_blur(g, fg, sigma)
    out = coarse + boost * (g - coarse)  # 0 on the background, where g and C are 0
    return out.astype(np.float32, copy=False)


@declare("unsharp_gradient", version="1",
         inputs=[GRADIENT_IN, MASK_IN],
         outputs=[Out("gradient", "gradient", doc="gradient with its fine part boosted")],
         params=[Float("threshold", 5.0, "slopes above it are discontinuities, set to 0", gt=0,
                       le=1e6),
                 Float("sigma", 4.0, "Gaussian width of the coarse part in pixels", gt=0,
                       le=512),
                 Float("boost", 3.0, "gain of the fine part (1 = unchanged)", ge=0, le=100)])
def unsharp_gradient_node(gradient, mask, threshold, sigma, boost, ctx):
    """Kerber 2007: outliers removed, then the gradient's fine part (g minus its Gaussian)
    boosted."""
    return unsharp(gradient, check_gradient(gradient, mask), threshold, sigma, boost)
