"""Gradients from normals: equation (lap) of the paper's section 6.2.

The formula runs as one compiled per-pixel kernel in float32 (numba through :mod:`nodes.jit`,
compiled or loaded only when the node runs), in the order the numpy expression evaluates it:
identical results for alpha 0, 1 and -1, within float32 rounding of the power otherwise
(numpy's vectorised powf and the C library's differ in the last bit).
"""

from __future__ import annotations

import numpy as np

from graph.node import Float, In, Out, declare

from .jit import njit, prange

NZ_MIN = 1e-3


def normals_to_gradient(normals, alpha=1.0, nz_min=NZ_MIN):
    """Target gradient g of a normal image, equation (lap) with the project's sign convention.

    ``g = -(nx, ny) * nz^alpha``. With ``alpha = -1`` this is ``(-nx/nz, -ny/nz)``, the exact
    gradient (dz/dx, dz/dy) of a height field whose normals are normalize(-dz/dx, -dz/dy, 1), so
    the solve integrates it back; larger alpha shrinks the gradient where nz is small (steep
    parts, silhouettes) and flattens the relief (the paper's alpha >= 0, default 1).

    Parameters
    ----------
    normals : (H, W, 3) array
        Unit normals (nx, ny, nz), x right, y up; background pixels hold (0, 0, 0).
    alpha : float
        The exponent alpha >= -1.
    nz_min : float
        nz is clamped to at least this before the power, so nz <= 0 (a normal facing away from
        the viewer) behaves like a nearly vertical face: finite, at most |(nx, ny)| / nz_min for
        alpha = -1, and nz_min^alpha times it otherwise.

    Returns
    -------
    g : (H, W, 2) float32 array (gx, gy); (0, 0) on the background and wherever the normal is
        not finite.
    """
    n = np.ascontiguousarray(normals, dtype=np.float32)
    if n.ndim != 3 or n.shape[-1] != 3:
        raise ValueError(f"normals must be (H, W, 3), got shape {n.shape}")
    power = {0.0: 0, 1.0: 1, -1.0: -1}.get(float(alpha), 2)
    g = np.empty(n.shape[:2] + (2,), np.float32)
    _gradient(n, power, np.float32(alpha), np.float32(nz_min), g)
    return g


@njit(cache=True)  # one thread: a short pass; parallel=True compiles 2-3x longer
def _gradient(n, power, alpha, nz_min, g):
    """g = -(nx, ny) max(nz, nz_min)^alpha per pixel, in float32 as the formula reads in numpy
    (``power``: 0, 1 or -1 for those exponents, 2 for np.power); (0, 0) where the normal is
    zero or not finite."""
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for i in prange(n.shape[0]):
        for j in range(n.shape[1]):
            nx, ny, nz = n[i, j, 0], n[i, j, 1], n[i, j, 2]
            ok = (np.isfinite(nx) and np.isfinite(ny) and np.isfinite(nz)
                  and (nx * nx + ny * ny + nz * nz) > zero)
            if not ok:
                g[i, j, 0] = zero
                g[i, j, 1] = zero
                continue
            nzc = max(nz, nz_min)
            if power == 0:
                s = one
            elif power == 1:
                s = nzc
            elif power == -1:
                s = one / nzc
            else:
                s = nzc ** alpha
            g[i, j, 0] = -nx * s
            g[i, j, 1] = -ny * s


@declare(
    "gradient", version="1",
    inputs=[In("normals", "normals")],
    outputs=[Out("gradient", "gradient", doc="(gx, gy) = (dz/dx, dz/dy)")],
    params=[Float("alpha", 1.0, "exponent of nz; -1 = exact integration, larger = flatter",
                  ge=-1, le=100),
            Float("nz_min", NZ_MIN, "nz is clamped to at least this (nz <= 0 stays finite)",
                  gt=0, le=1)],
)
def gradient_node(normals, alpha, nz_min, ctx):
    """Gradient g = -(nx, ny) * nz^alpha of a normal image, equation (lap)."""
    return normals_to_gradient(normals, alpha, nz_min)
