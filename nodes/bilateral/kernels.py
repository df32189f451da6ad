"""The bilateral filter's compiled kernels (numba, by nodes/jit.py's lazy ``njit``).

- :func:`contract_kernel`: one parity group's share of the series (``series.parity_groups``) at
  blocks of pixels, serial and without the GIL, so that the filter's threads run it beside the
  blurs (``evaluate``);
- :func:`exact_kernel`: the exact sums of the definition at given pixels, in parallel
  (``exact``).

Both are called from Python, neither calls another kernel. Each computes a pixel's floats in an
order fixed by that pixel's own inputs alone, so how the pixels are handed out (blocks,
threads) changes no float.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit, prange

#: Pixels the compiled contraction takes at a time (its rows of powers and sums stay in the
#: processor's cache).
CONTRACT_RUN = 1024


@njit(cache=True, nogil=True, boundscheck=False)
def contract_kernel(mat, col_j, col_x, col_y, odd, blurred, x, y, z, acc, at, blocks):
    """The contraction of one parity group (``series.ParityGroup``'s arrays) on the pixels of
    ``blocks``, ``CONTRACT_RUN`` pixels at a time. Per pixel t and column i of the group's block
    of M: ``s = m_i0 B_0 + (m_i1 B_1 + m_i2 B_2) + ...`` (pairs, in order), times x^a y^b of the
    column's even factor (each power the previous one times x or y), summed over the columns
    of each coordinate j in order, times the coordinate's odd factor, added to acc[j, at + t].
    Nothing depends on the other pixels, so the blocks change no float."""
    ncols, nb = mat.shape
    top = 0
    for i in range(ncols):
        top = max(top, col_x[i], col_y[i])
    px = np.empty((top + 1, CONTRACT_RUN), np.float32)
    py = np.empty((top + 1, CONTRACT_RUN), np.float32)
    s = np.empty(CONTRACT_RUN, np.float32)
    part = np.empty((3, CONTRACT_RUN), np.float32)
    for blk in range(blocks.shape[0]):
        for a in range(blocks[blk, 0], blocks[blk, 1], CONTRACT_RUN):
            n = min(CONTRACT_RUN, blocks[blk, 1] - a)
            xs = x[a:a + n]
            ys = y[a:a + n]
            zs = z[a:a + n]
            for t in range(n):
                px[0, t] = 1.0
                py[0, t] = 1.0
            for k in range(1, top + 1):
                for t in range(n):
                    px[k, t] = px[k - 1, t] * xs[t]
                    py[k, t] = py[k - 1, t] * ys[t]
            part[:, :n] = 0.0
            for i in range(ncols):
                m0 = mat[i, 0]
                b0 = blurred[0, a:a + n]
                for t in range(n):
                    s[t] = m0 * b0[t]
                e = 1
                while e + 1 < nb:
                    me = mat[i, e]
                    be = blurred[e, a:a + n]
                    mf = mat[i, e + 1]
                    bf = blurred[e + 1, a:a + n]
                    for t in range(n):
                        s[t] += me * be[t] + mf * bf[t]
                    e += 2
                if e < nb:
                    me = mat[i, e]
                    be = blurred[e, a:a + n]
                    for t in range(n):
                        s[t] += me * be[t]
                ex = px[col_x[i]]
                ey = py[col_y[i]]
                pj = part[col_j[i]]
                for t in range(n):
                    pj[t] += s[t] * ex[t] * ey[t]
            for j in range(3):
                pj = part[j]
                aj = acc[j, at + a:at + a + n]
                ox, oy, oz = odd[j, 0], odd[j, 1], odd[j, 2]
                for t in range(n):
                    v = pj[t]
                    if ox:
                        v *= xs[t]
                    if oy:
                        v *= ys[t]
                    if oz:
                        v *= zs[t]
                    aj[t] += v


@njit(parallel=True, cache=True)
def exact_kernel(unit, fg, g, r, inv2s2, pixels, out):
    """out[t] = the exact sum of the definition at flat pixel ``pixels[t]`` (float64 sums of
    the float32 channel-first unit normals ``unit`` over the foreground ``fg``, H x W bool;
    ``g`` the float64 taps of offsets -r..r, ``inv2s2`` = 1 / (2 sigma_s^2)), the pixels in
    parallel."""
    h, w = fg.shape
    for t in prange(pixels.size):
        i = pixels[t] // w
        j = pixels[t] % w
        px = np.float64(unit[0, i, j])
        py = np.float64(unit[1, i, j])
        pz = np.float64(unit[2, i, j])
        ax = 0.0
        ay = 0.0
        az = 0.0
        for di in range(max(0, i - r), min(h, i + r + 1)):
            gi = g[di - i + r]
            for dj in range(max(0, j - r), min(w, j + r + 1)):
                if not fg[di, dj]:
                    continue
                qx = np.float64(unit[0, di, dj])
                qy = np.float64(unit[1, di, dj])
                qz = np.float64(unit[2, di, dj])
                d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
                wt = gi * g[dj - j + r] * math.exp(-d2 * inv2s2)
                ax += wt * qx
                ay += wt * qy
                az += wt * qz
        out[t, 0] = ax
        out[t, 1] = ay
        out[t, 2] = az
