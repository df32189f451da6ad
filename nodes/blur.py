"""The truncated Gaussian blur of the bilateral filter's channels, as two compiled passes.

The filter's window is the square ``|p - q|_inf <= r``, ``r = ceil(3 sigma)`` (:func:`radius`),
with zero outside the picture (the filter's definition: docs/nodes.md), so its Gaussian is
exactly separable: a pass along the rows with the taps ``g(k) = exp(-k^2 / 2 sigma^2) / sum``,
``|k| <= r`` (:func:`taps`), then one along the columns.

Each output pixel of a pass is, in this order of float32 operations::

    acc = g0 x[0];  acc += g1 (x[-1] + x[1]) + g2 (x[-2] + x[2]);  acc += g3 (...) + g4 (...); ...

(taps in pairs, the last one alone when r is odd; a value beyond the region is 0, and taps
farther than the region is wide or tall are left out: they add zeros only, so a sigma far larger
than the picture costs what one as large as the picture does). No step depends on where the
pixel lies in the region, and numba keeps the order (no fast-math), so a pixel blurred within
any region that holds its window has the same float as in the whole picture (up to the sign of
a zero), and the compiled vector loops and their scalar tails agree bit for bit.

Both passes fold the symmetric kernel (one multiplication per pair of taps) and add two pairs
per trip through a row, so the running sums are loaded and stored half as often as with one
tap a trip.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit


def radius(sigma: float) -> int:
    """``r = ceil(3 sigma)``: the truncated Gaussian of ``sigma`` has the taps ``-r..r``, and the
    bilateral filter of spatial sigma ``sigma`` the window ``|p - q|_inf <= r`` (docs/nodes.md),
    ``2 r + 1`` pixels wide. The one place this radius is computed."""
    return int(math.ceil(3.0 * float(sigma)))


def taps(sigma: float) -> tuple[np.ndarray, int]:
    """The half kernel ``g[0..r]`` (float32, normalised over ``-r..r``) and ``r`` (:func:`radius`).

    The full kernel is ``g[r], ..., g[1], g[0], g[1], ..., g[r]``."""
    r = radius(sigma)
    k = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-(k * k) / (2.0 * float(sigma) ** 2))
    g = (g / g.sum()).astype(np.float32)
    return np.ascontiguousarray(g[r:]), r


@njit(cache=True, nogil=True, boundscheck=False)
def pass_rows(src, b0, b1, c0, c1, g, dst):
    """dst[i, c0:c1] = the row pass of src[i, c0:c1] (zero beyond those columns), i in [b0, b1).

    Compiled and unchecked: src and dst C-contiguous 2-D float32 arrays that hold those rows and
    columns, not the same array; ``g`` the half kernel of :func:`taps`."""
    n = c1 - c0
    r = max(min(g.shape[0] - 1, n - 1), 0)  # taps beyond the region's width add zeros only
    line = np.zeros(n + 2 * r, np.float32)
    g0 = g[0]
    for i in range(b0, b1):
        line[r:r + n] = src[i, c0:c1]
        acc = dst[i, c0:c1]
        mid = line[r:r + n]
        for j in range(n):
            acc[j] = g0 * mid[j]
        k = 1
        while k + 1 <= r:
            ga = g[k]
            gb = g[k + 1]
            p = line[r - k:r - k + n]
            q = line[r + k:r + k + n]
            p2 = line[r - k - 1:r - k - 1 + n]
            q2 = line[r + k + 1:r + k + 1 + n]
            for j in range(n):
                acc[j] += ga * (p[j] + q[j]) + gb * (p2[j] + q2[j])
            k += 2
        if k <= r:
            ga = g[k]
            p = line[r - k:r - k + n]
            q = line[r + k:r + k + n]
            for j in range(n):
                acc[j] += ga * (p[j] + q[j])


@njit(cache=True, nogil=True, boundscheck=False)
def pass_cols(src, i0, i1, c0, c1, t, u, g, dst):
    """dst[i - t, :] = the column pass at row i of src[i0:i1, c0:c1] (zero beyond those rows),
    i in [t, u).

    Compiled and unchecked: src and dst C-contiguous 2-D float32 arrays, not the same array,
    dst (u - t) x (c1 - c0), i0 <= t <= u <= i1; ``g`` the half kernel of :func:`taps`."""
    r = max(min(g.shape[0] - 1, i1 - i0 - 1), 0)  # taps beyond the region's height: zeros
    n = c1 - c0
    zero = np.zeros(n, np.float32)
    g0 = g[0]
    for i in range(t, u):
        acc = dst[i - t]
        mid = src[i, c0:c1]
        for j in range(n):
            acc[j] = g0 * mid[j]
        k = 1
        while k <= r:
            a, b = i - k, i + k
            p = src[a, c0:c1] if a >= i0 else zero
            q = src[b, c0:c1] if b < i1 else zero
            if k + 1 <= r:
                ga = g[k]
                gb = g[k + 1]
                p2 = src[a - 1, c0:c1] if a - 1 >= i0 else zero
                q2 = src[b + 1, c0:c1] if b + 1 < i1 else zero
                for j in range(n):
                    acc[j] += ga * (p[j] + q[j]) + gb * (p2[j] + q2[j])
                k += 2
            else:
                ga = g[k]
                for j in range(n):
                    acc[j] += ga * (p[j] + q[j])
                k += 1


def blur(src: np.ndarray, sigma: float) -> np.ndarray:
    """The whole picture blurred by the truncated Gaussian of ``sigma`` (zero outside the
    picture): float32, the row pass first."""
    src = np.ascontiguousarray(src, dtype=np.float32)
    if src.ndim != 2:
        raise ValueError("blur takes a 2-D picture")
    g, _ = taps(sigma)
    h, w = src.shape
    mid = np.empty_like(src)
    pass_rows(src, 0, h, 0, w, g, mid)
    out = np.empty_like(src)
    pass_cols(mid, 0, h, 0, w, 0, h, g, out)
    return out
