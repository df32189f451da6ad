"""The bilateral filter on normal images and the decomposition into base and detail layers.

The filter is the paper's bilateral filter for normal images (section 4.1, the unnumbered
equation before equation (nfilter)), as docs/nodes.md defines it::

    N_S(p) = normalize( sum_q N(q) exp(-|p-q|^2 / 2 sigma_c^2) exp(-|N(p)-N(q)|^2 / 2 sigma_s^2) )

over the foreground pixels q of the square window ``|p-q|_inf <= r``, ``r = ceil(3 sigma_c)``
(``nodes.blur.radius``), clipped at the image border, for foreground p only. The
decomposition is D = N (-) N_S, equation (nfilter).

It is computed as a polynomial series in N(p).N(q) whose terms are separable Gaussian blurs,
with a guaranteed bound on every pixel's error; the pixels whose bound may exceed ``CHECK_DEG``
(0.08 degree) are recomputed with the exact sum, so every result is within that of the
definition, plus float32 rounding. A pixel's float does not depend on the strips of rows or the
bands the picture is cut into, nor on the number of threads.

- ``series``: the Chebyshev series of the range kernel, its factorisation into blurs;
- ``evaluate``: the series evaluation, in strips and rounds of blurs, and the error bound;
- ``bands``: where the blurs run (near the foreground only);
- ``kernels``: the compiled contraction and exact sums;
- ``exact``: the exact sums of the definition;
- ``cost``: the choice of the series degree;
- ``schedule``: the filter's threads and tasks;
- ``vectors``: lengths, the foreground, unit normals, the normalisation of the sums;
- ``filtering``: :func:`bilateral_filter` and :func:`bilateral_split`;
- ``node``: the ``bilateral_split`` node.

The constants named here are read-only copies: a test that changes one sets it on its module.
"""

from .cost import (MAX_DEGREE, SERIES_TOL_SMALL_WINDOW, SMALL_WINDOW, degree_for,
                   short_series_pays)
from .evaluate import CHECK_DEG
from .exact import FEW_TERMS, TooCostly
from .filtering import bilateral_filter, bilateral_split
from .node import bilateral_split_node
from .series import SERIES_TOL, series_degree
from .vectors import foreground

__all__ = ["CHECK_DEG", "FEW_TERMS", "MAX_DEGREE", "SERIES_TOL", "SERIES_TOL_SMALL_WINDOW",
           "SMALL_WINDOW", "TooCostly", "bilateral_filter", "bilateral_split", "bilateral_split_node",
           "degree_for", "foreground", "series_degree", "short_series_pays"]
