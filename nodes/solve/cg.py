"""Conjugate gradients on the level-0 operator, preconditioned by the V-cycle, and its
deflation by the constants of each 4-connected component (free boundary, lambda > 0)."""

from __future__ import annotations

import numpy as np

from ..jit import njit, prange
from ..regions import label4


@njit(cache=True)
def residual_norms(act, diag, x, b):
    """|b - A x|^2 and |b|^2 over the active pixels of the level-0 grid."""
    n, m = act.shape[0] - 2, act.shape[1] - 2
    rr = 0.0
    bb = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            if act[i, j]:
                r = b[i, j] - diag[i, j] * x[i, j] + (x[i - 1, j] + x[i + 1, j]
                                                       + x[i, j - 1] + x[i, j + 1])
                rr += r * r
                bb += b[i, j] * b[i, j]
    return rr, bb


# The conjugate gradients' vector steps run over fixed pieces of the segments side by side
# (``chunks``: segment bounds); a sum is the sum of the pieces' sums in order, the same on
# any number of threads.


@njit(cache=True)
def _apply_run(segs, c0, c1, diag, x, y):
    s = 0.0
    for c in range(c0, c1):
        i = segs[c, 0]
        for j in range(segs[c, 1], segs[c, 2]):
            v = diag[i, j] * x[i, j] - (x[i - 1, j] + x[i + 1, j] + x[i, j - 1] + x[i, j + 1])
            y[i, j] = v
            s += v * x[i, j]
    return s


@njit(cache=True)
def _dot_run(segs, c0, c1, a, b):
    s = 0.0
    for c in range(c0, c1):
        i = segs[c, 0]
        for j in range(segs[c, 1], segs[c, 2]):
            s += a[i, j] * b[i, j]
    return s


@njit(cache=True)
def _update_run(segs, c0, c1, x, r, p, Ap, alpha):
    s = 0.0
    for c in range(c0, c1):
        i = segs[c, 0]
        for j in range(segs[c, 1], segs[c, 2]):
            x[i, j] += alpha * p[i, j]
            v = r[i, j] - alpha * Ap[i, j]
            r[i, j] = v
            s += v * v
    return s


@njit(cache=True, inline="always")
def _in_order(piece):
    total = 0.0
    for t in range(piece.shape[0]):
        total += piece[t]
    return total


@njit(cache=True, parallel=True)
def _apply0s(segs, chunks, diag, x, y):
    """y = A x at active pixels (y stays 0 elsewhere); returns x . y."""
    piece = np.zeros(chunks.shape[0] - 1)
    for t in prange(piece.shape[0]):
        piece[t] = _apply_run(segs, chunks[t], chunks[t + 1], diag, x, y)
    return _in_order(piece)


@njit(cache=True, parallel=True)
def _dot_s(segs, chunks, a, b):
    piece = np.zeros(chunks.shape[0] - 1)
    for t in prange(piece.shape[0]):
        piece[t] = _dot_run(segs, chunks[t], chunks[t + 1], a, b)
    return _in_order(piece)


@njit(cache=True, parallel=True)
def _cg_update_s(segs, chunks, x, r, p, Ap, alpha):
    """x += alpha p; r -= alpha Ap; returns |r|^2."""
    piece = np.zeros(chunks.shape[0] - 1)
    for t in prange(piece.shape[0]):
        piece[t] = _update_run(segs, chunks[t], chunks[t + 1], x, r, p, Ap, alpha)
    return _in_order(piece)


@njit(cache=True, parallel=True)
def _cg_direction_s(segs, chunks, p, z, beta):
    for t in prange(chunks.shape[0] - 1):
        for c in range(chunks[t], chunks[t + 1]):
            i = segs[c, 0]
            for j in range(segs[c, 1], segs[c, 2]):
                p[i, j] = z[i, j] + beta * p[i, j]


@njit(cache=True)
def _component_sums(lab, v, k):
    s = np.zeros(k + 1)
    n, m = lab.shape
    for i in range(n):
        for j in range(m):
            s[lab[i, j]] += v[i, j]
    s[0] = 0.0
    return s


@njit(cache=True)
def _deflate_pre(lab, q, lam2, r, r1):
    """r1 = r - A Q r, where Q r = q[lab] is constant on each component (so A Q r = lam2 Q r)."""
    n, m = lab.shape
    for i in range(n):
        for j in range(m):
            r1[i, j] = r[i, j] - lam2 * q[lab[i, j]] if lab[i, j] else 0.0


@njit(cache=True)
def _deflate_residual_sums(lab, act, diag, z, r1, k):
    """Per component, the sum of r1 - A z (without storing it)."""
    s = np.zeros(k + 1)
    n, m = act.shape[0] - 2, act.shape[1] - 2
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            if act[i, j]:
                az = diag[i, j] * z[i, j] - (z[i - 1, j] + z[i + 1, j] + z[i, j - 1]
                                             + z[i, j + 1])
                s[lab[i, j]] += r1[i, j] - az
    s[0] = 0.0
    return s


@njit(cache=True)
def _add_by_label(lab, v, z):
    n, m = lab.shape
    for i in range(n):
        for j in range(m):
            if lab[i, j]:
                z[i, j] += v[lab[i, j]]


class Deflated:
    """The V-cycle balanced with the constants of each 4-connected component (free boundary,
    lambda > 0): B = Q + (I - Q A) V (I - A Q), Q = Z (Z^T A Z)^-1 Z^T with Z the components'
    indicator vectors. Small or thin components, whose constant the coarse grids cannot
    represent, have an eigenvalue near lambda^2 that would otherwise cost one CG iteration
    each; Z^T A Z is diagonal (lambda^2 times the component sizes) because no edge joins two
    components."""

    def __init__(self, mg, act, diag, lam2):
        self.mg, self.act, self.diag, self.lam2 = mg, act, diag, lam2
        self.lab, k = label4(act > 0)
        self.k = k
        size = np.bincount(self.lab.ravel(), minlength=k + 1).astype(np.float64)
        self.coef = np.zeros(k + 1)
        self.coef[1:] = 1.0 / (lam2 * size[1:])
        self.r1 = np.zeros(act.shape)

    def cycle(self, r, z):
        q = _component_sums(self.lab, r, self.k) * self.coef
        _deflate_pre(self.lab, q, self.lam2, r, self.r1)
        self.mg.cycle(self.r1, z)
        s2 = _deflate_residual_sums(self.lab, self.act, self.diag, z, self.r1, self.k)
        _add_by_label(self.lab, q + s2 * self.coef, z)
        return z


def pcg(segs, chunks, diag, b, pre, tol, maxiter, progress=None, work=None):
    """Conjugate gradients on the level-0 operator (active pixels ``segs``, in the pieces
    ``chunks`` of segment bounds), preconditioned by ``pre.cycle``. All vectors are zero off
    the active pixels.

    ``work``: a list to keep the work vectors in for the next call with the same ``segs``
    (they are zero off the active pixels, and that never changes); x is returned, not kept."""
    x = np.zeros_like(b)
    bnorm = np.sqrt(_dot_s(segs, chunks, b, b))
    history = []
    if bnorm == 0.0:
        return x, history
    if work:
        r, z, Ap, p = work
        r[...] = b
    else:
        r = b.copy()
        z = np.zeros_like(b)  # its active values are not read by the cycle
        Ap = np.empty_like(b)  # written and read at active pixels only
        p = np.zeros_like(b)
        if work is not None:
            work.extend((r, z, Ap, p))
    pre.cycle(r, z)
    p[...] = z
    rz = _dot_s(segs, chunks, r, z)
    for it in range(maxiter):
        pAp = _apply0s(segs, chunks, diag, p, Ap)
        if pAp <= 0.0:
            break
        alpha = rz / pAp
        rr = _cg_update_s(segs, chunks, x, r, p, Ap, alpha)
        rel = np.sqrt(rr) / bnorm
        history.append(rel)
        if progress is not None:
            progress.update(1)
        if rel <= tol:
            break
        pre.cycle(r, z)
        rz_new = _dot_s(segs, chunks, r, z)
        _cg_direction_s(segs, chunks, p, z, rz_new / rz)
        rz = rz_new
    return x, history


def component_mean_zero(z, fg):
    """Subtract from z the mean of each 4-connected foreground component (in place)."""
    lab, k = label4(fg)
    if k == 0:
        return z
    s = np.bincount(lab.ravel(), weights=z.ravel(), minlength=k + 1)
    c = np.bincount(lab.ravel(), minlength=k + 1).astype(np.float64)
    mean = s / np.maximum(c, 1)
    mean[0] = 0.0
    z -= mean[lab]
    return z
