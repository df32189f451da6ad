"""Assembly of equation (screened): the right-hand side lambda^2 h - div g, the diagonal
(counted edges + lambda^2) and the active pixels, on grids with a one-pixel ghost frame; and the
sparse matrix, for tests and benchmarks."""

from __future__ import annotations

import numpy as np

from ..jit import njit, readonly


@njit(cache=True)
def _assemble(gx, gy, fg, h, use_h, lam2, zero, act, diag, b):
    """Fill the ghost-framed level-0 arrays: ``b = lambda^2 h - div g`` and ``diag`` = counted
    edges + lambda^2 on foreground pixels; ``act`` marks pixels with an equation.

    Returns how many foreground pixels have a non-finite gradient, and how many others a
    non-finite h."""
    H, W = fg.shape
    bad_g = 0
    bad_h = 0
    for i in range(H):
        for j in range(W):
            if not fg[i, j]:
                continue
            gxc = gx[i, j]
            gyc = gy[i, j]
            if not (np.isfinite(gxc) and np.isfinite(gyc)):
                bad_g += 1
                continue
            cnt = 0.0
            div = 0.0
            # right edge: outward gradient +gx
            if j + 1 < W and fg[i, j + 1]:
                div += 0.5 * (gxc + gx[i, j + 1])
                cnt += 1.0
            elif zero:
                div += gxc
                cnt += 1.0
            # left edge: outward -gx
            if j > 0 and fg[i, j - 1]:
                div -= 0.5 * (gxc + gx[i, j - 1])
                cnt += 1.0
            elif zero:
                div -= gxc
                cnt += 1.0
            # upper edge (row above = +y): outward +gy
            if i > 0 and fg[i - 1, j]:
                div += 0.5 * (gyc + gy[i - 1, j])
                cnt += 1.0
            elif zero:
                div += gyc
                cnt += 1.0
            # lower edge: outward -gy
            if i + 1 < H and fg[i + 1, j]:
                div -= 0.5 * (gyc + gy[i + 1, j])
                cnt += 1.0
            elif zero:
                div -= gyc
                cnt += 1.0
            v = -div
            if use_h:
                hv = h[i, j]
                if not np.isfinite(hv):
                    bad_h += 1
                    continue
                v += lam2 * hv
            d = cnt + lam2
            if d > 0.0:
                act[i + 1, j + 1] = 1
                diag[i + 1, j + 1] = d
                b[i + 1, j + 1] = v
    return bad_g, bad_h


def _padded_size(n):
    """Interior size along one axis: odd when the multigrid will coarsen it."""
    return n + 1 if (n > 3 and n % 2 == 0) else n


def assemble_padded(gradient, fg, h, lam, boundary):
    """The ghost-framed arrays ``act, diag, b`` of :func:`_assemble`, and ``bad``: how many
    foreground pixels have a non-finite gradient, and how many others (lambda > 0) a non-finite
    h, as a pair."""
    H, W = fg.shape
    na, ma = _padded_size(H), _padded_size(W)
    act = ghost(na, ma, np.uint8)
    diag = ghost(na, ma)
    b = ghost(na, ma)
    g = np.asarray(gradient)
    if g.dtype not in (np.float32, np.float64):
        g = g.astype(np.float64)
    lam2 = float(lam) ** 2
    use_h = h is not None and lam2 > 0
    harr = np.asarray(h) if use_h else np.zeros((1, 1), g.dtype)
    if harr.dtype != g.dtype:
        harr = harr.astype(g.dtype)
    g = readonly(g)  # read-only inputs whatever their source: one compiled version a dtype
    bad = _assemble(g[..., 0], g[..., 1], readonly(np.ascontiguousarray(fg)), readonly(harr),
                    use_h, lam2, boundary == "zero", act, diag, b)
    return act, diag, b, bad


def system_rhs(gradient, mask=None, h=None, lam=0.0, boundary="zero"):
    """Right-hand side ``lambda^2 h - div g`` of equation (screened) and the diagonal of its matrix.

    Returns ``(b, diag, fg)`` as H x W float64, float64, bool; ``diag`` = counted edges +
    lambda^2 on foreground pixels (0 on the background). Background entries of ``b`` are zero.
    """
    g = np.asarray(gradient)
    H, W = g.shape[:2]
    fg = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool)
    act, diag, b, _ = assemble_padded(g, fg, h, lam, boundary)
    sl = (slice(1, H + 1), slice(1, W + 1))
    return b[sl].copy(), np.where(act[sl] > 0, diag[sl], 0.0), fg


def _edge_counts(fg, boundary):
    H, W = fg.shape
    fpx = np.pad(fg, ((0, 0), (1, 1)))
    fpy = np.pad(fg, ((1, 1), (0, 0)))
    if boundary == "zero":
        onx = fpx[:, :-1] | fpx[:, 1:]
        ony = fpy[:-1] | fpy[1:]
    else:
        onx = fpx[:, :-1] & fpx[:, 1:]
        ony = fpy[:-1] & fpy[1:]
    return (onx[:, 1:].astype(np.int8) + onx[:, :-1] + ony[:-1] + ony[1:]).astype(np.float64)


def system_matrix(mask, lam=0.0, boundary="zero"):
    """The sparse matrix ``L + lambda^2 I`` of equation (screened) on the foreground pixels.

    Unknowns are the foreground pixels in row-major order (``np.flatnonzero(mask)``). Used by the
    tests and the benchmark (as the system handed to other solvers).
    """
    import scipy.sparse as sp

    fg = np.asarray(mask, bool)
    H, W = fg.shape
    count = _edge_counts(fg, boundary)
    idx = -np.ones((H, W), np.int64)
    n = int(fg.sum())
    idx[fg] = np.arange(n)
    rows, cols = [], []
    hx = fg[:, :-1] & fg[:, 1:]
    rows.append(idx[:, :-1][hx]); cols.append(idx[:, 1:][hx])
    vy = fg[:-1] & fg[1:]
    rows.append(idx[:-1][vy]); cols.append(idx[1:][vy])
    r = np.concatenate(rows); c = np.concatenate(cols)
    off = sp.coo_matrix((-np.ones(len(r)), (r, c)), shape=(n, n))
    d = sp.diags(count[fg] + float(lam) ** 2)
    return (off + off.T + d).tocsr()


def ghost(n, m, dtype=np.float64):
    return np.zeros((n + 2, m + 2), dtype)
