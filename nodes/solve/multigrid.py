"""Geometric multigrid V-cycle for L + lambda^2 I on a masked grid."""

from __future__ import annotations

import numpy as np

from ..jit import njit, prange
from .assembly import ghost

# Geometric multigrid on a masked grid. Every level's arrays carry a one-pixel ghost frame
# (always inactive, value 0). Level 0 is the 5-point operator (off-diagonals -1 between active
# neighbours, ``diag`` on the diagonal); coarser levels store 9-point stencils S[i, j, k] with
# k = 3 * (di + 1) + (dj + 1) for the neighbour at (i + di, j + dj). A value is kept 0 at every
# inactive point, so kernels need no neighbour tests.


@njit(cache=True)
def _segments(act):
    """Runs of active pixels of the level-0 grid: rows (i, j0, j1), j0 <= j < j1, so that the
    level-0 kernels never visit the background."""
    n, m = act.shape[0] - 2, act.shape[1] - 2
    count = 0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            if act[i, j] and not act[i, j - 1]:
                count += 1
    segs = np.empty((count, 3), np.int64)
    c = 0
    for i in range(1, n + 1):
        j = 1
        while j <= m:
            if act[i, j]:
                j0 = j
                while j <= m and act[i, j]:
                    j += 1
                segs[c, 0] = i
                segs[c, 1] = j0
                segs[c, 2] = j
                c += 1
            else:
                j += 1
    return segs


@njit(cache=True, inline="always")
def _residual_seg(segs, c, diag, x, b, r):
    i = segs[c, 0]
    for j in range(segs[c, 1], segs[c, 2]):
        r[i, j] = b[i, j] - diag[i, j] * x[i, j] + (x[i - 1, j] + x[i + 1, j]
                                                     + x[i, j - 1] + x[i, j + 1])


@njit(cache=True, inline="always")
def _prolong_seg(segs, c, xc, x, cy, cx):
    i = segs[c, 0]
    I0, a0, I1, a1 = _coarse_of(i, cy)
    for j in range(segs[c, 1], segs[c, 2]):
        J0, b0, J1, b1 = _coarse_of(j, cx)
        x[i, j] += (a0 * (b0 * xc[I0, J0] + b1 * xc[I0, J1])
                    + a1 * (b0 * xc[I1, J0] + b1 * xc[I1, J1]))


@njit(cache=True)
def _gs0_forward_run(segs, c0, c1, rc0, rc1, idiag, diag, x, b, r, from_zero, residual):
    """One Gauss-Seidel sweep over the segments c0 <= c < c1 in reading order.

    ``from_zero``: x is taken as 0 on entry and not read (every active pixel of the run is
    overwritten), which saves clearing it. ``residual``: r = b - A x is written too for the
    segments rc0 <= c < rc1 (within the run), two rows behind the sweep, where x is final (one
    pass over the grid instead of two). The pixel to the left, just computed, enters the sum
    last, so that the sweep's dependency chain is one addition and one product per pixel."""
    rc = rc0  # the next segment whose residual is due
    for c in range(c0, c1):
        i = segs[c, 0]
        if residual:
            while rc < rc1 and segs[rc, 0] <= i - 2:
                _residual_seg(segs, rc, diag, x, b, r)
                rc += 1
        for j in range(segs[c, 1], segs[c, 2]):
            if from_zero:
                x[i, j] = (b[i, j] + x[i - 1, j] + x[i, j - 1]) * idiag[i, j]
            else:
                x[i, j] = ((b[i, j] + x[i - 1, j] + x[i + 1, j] + x[i, j + 1])
                           + x[i, j - 1]) * idiag[i, j]
    if residual:
        while rc < rc1:
            _residual_seg(segs, rc, diag, x, b, r)
            rc += 1


@njit(cache=True)
def _gs0_backward_run(segs, c0, c1, pc0, pc1, idiag, x, b, xc, cy, cx, prolong):
    """One Gauss-Seidel sweep over the segments c0 <= c < c1 in reverse reading order; with
    ``prolong`` the coarse correction P xc is added to the segments pc0 <= c < pc1 (within the
    run), each row just before the sweep first reads it (one pass instead of two). The pixel to
    the right enters the sum last."""
    pc = pc1 - 1  # the last segment not yet corrected
    for cc in range(c1 - c0):
        c = c1 - 1 - cc
        i = segs[c, 0]
        if prolong:
            while pc >= pc0 and segs[pc, 0] >= i - 1:
                _prolong_seg(segs, pc, xc, x, cy, cx)
                pc -= 1
        j0, j1 = segs[c, 1], segs[c, 2]
        for jj in range(j1 - j0):
            j = j1 - 1 - jj
            x[i, j] = ((b[i, j] + x[i - 1, j] + x[i + 1, j] + x[i, j - 1])
                       + x[i, j + 1]) * idiag[i, j]


@njit(cache=True, parallel=True)
def _gs0_forward(segs, part, sep, idiag, diag, x, b, r, from_zero, residual):
    """The level-0 forward sweep in the order of the row bands (see :func:`_row_parts`): the
    bands, which share no pixel pair, side by side, then the separator rows between them.

    ``part[p]`` = (c0, c1, rc0, rc1): band p's segments and those whose residual the band can
    write (rows not next to a separator); ``sep[q]`` = (c0, c1, rc0, rc1): separator q's row
    and the three rows around it, whose residual is written once it is swept."""
    if from_zero:
        # the bands' first and last rows read the separators as "x before the sweep": 0
        for q in range(sep.shape[0]):
            for c in range(sep[q, 0], sep[q, 1]):
                i = segs[c, 0]
                for j in range(segs[c, 1], segs[c, 2]):
                    x[i, j] = 0.0
    for p in prange(part.shape[0]):
        _gs0_forward_run(segs, part[p, 0], part[p, 1], part[p, 2], part[p, 3], idiag, diag, x,
                         b, r, from_zero, residual)
    no = np.bool_(False)  # a typed constant: a literal argument would compile another version
    for q in range(sep.shape[0]):
        _gs0_forward_run(segs, sep[q, 0], sep[q, 1], sep[q, 0], sep[q, 0], idiag, diag, x, b, r,
                         no, no)
        if residual:
            for c in range(sep[q, 2], sep[q, 3]):
                _residual_seg(segs, c, diag, x, b, r)


@njit(cache=True, parallel=True)
def _gs0_backward(segs, part, sep, idiag, x, b, xc, cy, cx, prolong):
    """The level-0 backward sweep: the exact reverse of :func:`_gs0_forward`'s order (the
    separator rows first, then the bands side by side, each from its end), so that the V-cycle
    stays symmetric. With ``prolong`` the coarse correction is added to each row before the
    sweep first reads it: the rows around the separators first, the rest inside the bands."""
    no = np.bool_(False)  # a typed constant, as in _gs0_forward
    for q in range(sep.shape[0]):
        if prolong:
            for c in range(sep[q, 2], sep[q, 3]):
                _prolong_seg(segs, c, xc, x, cy, cx)
        _gs0_backward_run(segs, sep[q, 0], sep[q, 1], sep[q, 0], sep[q, 0], idiag, x, b, xc, cy,
                          cx, no)
    for p in prange(part.shape[0]):
        _gs0_backward_run(segs, part[p, 0], part[p, 1], part[p, 2], part[p, 3], idiag, x, b,
                          xc, cy, cx, prolong)


@njit(cache=True, inline="always")
def _offdiag9(S, x, i, j):
    """Sum over the 8 neighbours of S[i, j, k] x[neighbour k] (unrolled)."""
    return (S[i, j, 0] * x[i - 1, j - 1] + S[i, j, 1] * x[i - 1, j] + S[i, j, 2] * x[i - 1, j + 1]
            + S[i, j, 3] * x[i, j - 1] + S[i, j, 5] * x[i, j + 1]
            + S[i, j, 6] * x[i + 1, j - 1] + S[i, j, 7] * x[i + 1, j]
            + S[i, j, 8] * x[i + 1, j + 1])


@njit(cache=True)
def _residual9_rows(act, S, x, b, r, i0, i1):
    m = act.shape[1] - 2
    for i in range(i0, i1):
        for j in range(1, m + 1):
            if act[i, j]:
                r[i, j] = b[i, j] - S[i, j, 4] * x[i, j] - _offdiag9(S, x, i, j)
            else:
                r[i, j] = 0.0


@njit(cache=True, parallel=True)
def _residual9_bands(act, S, x, b, r, rows):
    """r = b - A x on a 9-point level, the row bands rows[k] <= i < rows[k + 1] side by side
    (one band: here, with no parallel launch)."""
    if rows.shape[0] == 2:
        _residual9_rows(act, S, x, b, r, rows[0], rows[1])
        return
    for k in prange(rows.shape[0] - 1):
        _residual9_rows(act, S, x, b, r, rows[k], rows[k + 1])


@njit(cache=True)
def _gs9_run(act, idiag, S, x, b, forward, i0, i1):
    """One Gauss-Seidel sweep over the rows i0 <= i < i1 of a 9-point level (``idiag``: inverse
    diagonal, 0 if inactive). The neighbour just computed (left going forward, right going
    backward) enters last, so that the dependency chain is one product, one subtraction and
    one product per point."""
    m = idiag.shape[1] - 2
    for ii in range(i1 - i0):
        i = i0 + ii if forward else i1 - 1 - ii
        for jj in range(m):
            j = jj + 1 if forward else m - jj
            if act[i, j]:
                rest = (S[i, j, 0] * x[i - 1, j - 1] + S[i, j, 1] * x[i - 1, j]
                        + S[i, j, 2] * x[i - 1, j + 1] + S[i, j, 6] * x[i + 1, j - 1]
                        + S[i, j, 7] * x[i + 1, j] + S[i, j, 8] * x[i + 1, j + 1])
                if forward:
                    v = (b[i, j] - (rest + S[i, j, 5] * x[i, j + 1])) - S[i, j, 3] * x[i, j - 1]
                else:
                    v = (b[i, j] - (rest + S[i, j, 3] * x[i, j - 1])) - S[i, j, 5] * x[i, j + 1]
                x[i, j] = v * idiag[i, j]


@njit(cache=True, parallel=True)
def _gs9_bands(act, idiag, S, x, b, forward, lo, hi, seps):
    """One Gauss-Seidel sweep of a 9-point level in the order of its row bands (see
    :func:`_row_parts`): forward, the bands lo[p] <= i < hi[p] side by side, then the separator
    rows; backward, the exact reverse. One band: swept here, with no parallel launch."""
    if lo.shape[0] == 1:
        _gs9_run(act, idiag, S, x, b, forward, lo[0], hi[0])
        return
    if not forward:  # (the direction passed as ``forward``: a literal would compile another
        for q in range(seps.shape[0]):  # version of _gs9_run)
            _gs9_run(act, idiag, S, x, b, forward, seps[q], seps[q] + 1)
    for p in prange(lo.shape[0]):
        _gs9_run(act, idiag, S, x, b, forward, lo[p], hi[p])
    if forward:
        for q in range(seps.shape[0]):
            _gs9_run(act, idiag, S, x, b, forward, seps[q], seps[q] + 1)


@njit(cache=True)
def _coarse_of(q, coarsen):
    """Coarse points interpolating to fine index q along one axis: (J0, w0, J1, w1)."""
    if not coarsen:
        return q, 1.0, q, 0.0
    if q % 2 == 1:
        return (q + 1) // 2, 1.0, (q + 1) // 2, 0.0
    return q // 2, 0.5, q // 2 + 1, 0.5


@njit(cache=True)
def _restrict_rows(actc, r, bc, cy, cx, I0, I1):
    """bc = P^T r on the coarse rows I0 <= I < I1 (r is zero at inactive fine points; bc zero
    at inactive coarse points)."""
    mc = actc.shape[1] - 2
    for I in range(I0, I1):
        fi = 2 * I - 1 if cy else I
        for J in range(1, mc + 1):
            if not actc[I, J]:
                bc[I, J] = 0.0
                continue
            fj = 2 * J - 1 if cx else J
            if cy and cx:
                s = (r[fi, fj] + 0.5 * (r[fi - 1, fj] + r[fi + 1, fj] + r[fi, fj - 1]
                                        + r[fi, fj + 1])
                     + 0.25 * (r[fi - 1, fj - 1] + r[fi - 1, fj + 1] + r[fi + 1, fj - 1]
                               + r[fi + 1, fj + 1]))
            elif cy:
                s = r[fi, fj] + 0.5 * (r[fi - 1, fj] + r[fi + 1, fj])
            else:
                s = r[fi, fj] + 0.5 * (r[fi, fj - 1] + r[fi, fj + 1])
            bc[I, J] = s


@njit(cache=True, parallel=True)
def _restrict_bands(actc, r, bc, cy, cx, rows):
    """:func:`_restrict_rows` on the coarse row bands rows[k] <= I < rows[k + 1] side by side
    (one band: here, with no parallel launch)."""
    if rows.shape[0] == 2:
        _restrict_rows(actc, r, bc, cy, cx, rows[0], rows[1])
        return
    for k in prange(rows.shape[0] - 1):
        _restrict_rows(actc, r, bc, cy, cx, rows[k], rows[k + 1])


@njit(cache=True)
def _prolong_rows(act, xc, x, cy, cx, i0, i1):
    """x += P xc at the active fine points of the rows i0 <= i < i1."""
    m = act.shape[1] - 2
    for i in range(i0, i1):
        I0, a0, I1, a1 = _coarse_of(i, cy)
        for j in range(1, m + 1):
            if act[i, j]:
                J0, b0, J1, b1 = _coarse_of(j, cx)
                x[i, j] += (a0 * (b0 * xc[I0, J0] + b1 * xc[I0, J1])
                            + a1 * (b0 * xc[I1, J0] + b1 * xc[I1, J1]))


@njit(cache=True, parallel=True)
def _prolong_bands(act, xc, x, cy, cx, rows):
    """:func:`_prolong_rows` on the fine row bands rows[k] <= i < rows[k + 1] side by side
    (one band: here, with no parallel launch)."""
    if rows.shape[0] == 2:
        _prolong_rows(act, xc, x, cy, cx, rows[0], rows[1])
        return
    for k in prange(rows.shape[0] - 1):
        _prolong_rows(act, xc, x, cy, cx, rows[k], rows[k + 1])


@njit(cache=True, inline="always")
def _galerkin_point(act, S, diag, five, acc, fi0, fj0, cy, cx):
    """Row (I, J) of P^T A P, accumulated in ``acc`` (9 offsets, float64), for the coarse point
    whose fine image is (fi0, fj0). Returns whether P's column has any active support."""
    for k in range(9):
        acc[k] = 0.0
    any_act = False
    # fine index of coarse I along each axis is fi0; coarse offsets are taken relative to it
    I = (fi0 + 1) // 2 if cy else fi0
    J = (fj0 + 1) // 2 if cx else fj0
    for di in range(-1, 2):
        if di != 0 and not cy:
            continue
        pi = fi0 + di
        wi = 1.0 if di == 0 else 0.5
        for dj in range(-1, 2):
            if dj != 0 and not cx:
                continue
            pj = fj0 + dj
            if not act[pi, pj]:
                continue
            any_act = True
            w = wi * (1.0 if dj == 0 else 0.5)
            for k in range(9):
                ei = k // 3 - 1
                ej = k % 3 - 1
                if five:
                    if k == 4:
                        a = diag[pi, pj]
                    elif ei != 0 and ej != 0:
                        continue
                    else:
                        a = -1.0
                else:
                    a = np.float64(S[pi, pj, k])
                    if a == 0.0:
                        continue
                qi = pi + ei
                qj = pj + ej
                if not act[qi, qj]:
                    continue
                Q0, u0, Q1, u1 = _coarse_of(qi, cy)
                R0, v0, R1, v1 = _coarse_of(qj, cx)
                c = w * a
                acc[3 * (Q0 - I + 1) + (R0 - J + 1)] += c * u0 * v0
                if v1 != 0.0:
                    acc[3 * (Q0 - I + 1) + (R1 - J + 1)] += c * u0 * v1
                if u1 != 0.0:
                    acc[3 * (Q1 - I + 1) + (R0 - J + 1)] += c * u1 * v0
                    if v1 != 0.0:
                        acc[3 * (Q1 - I + 1) + (R1 - J + 1)] += c * u1 * v1
    return any_act


@njit(cache=True)
def _galerkin(act, S, diag, five, uni, ref_in, actc, Sc, unic, ref_out, cy, cx, nc, mc):
    """Sc = P^T A P for the fine operator A (5-point from ``diag`` when ``five``, else S), on
    the first nc x mc interior points of the coarse arrays (ghost-framed, maybe padded).

    ``uni`` flags fine points whose row is the interior stencil ``ref_in`` (9 values); a coarse
    point whose 5 x 5 fine neighbourhood is all flagged gets the coarse interior stencil
    ``ref_out`` (computed here once) and is flagged in ``unic``. Sc is made exactly symmetric.
    """
    acc = np.zeros(9)
    shortcut = cy and cx
    if shortcut:
        # the interior stencil of the coarse level, from a patch of interior fine points
        pact = np.ones((7, 7), np.uint8)
        pS = np.empty((7, 7, 9), S.dtype)
        pd = np.empty((7, 7))
        for a_ in range(7):
            for b_ in range(7):
                for k in range(9):
                    pS[a_, b_, k] = ref_in[k]
                pd[a_, b_] = ref_in[4]
        # (shortcut is True here: a literal True would compile another _coarse_of)
        _galerkin_point(pact, pS, pd, five, acc, 3, 3, shortcut, shortcut)
        for k in range(9):
            ref_out[k] = acc[k]
    for I in range(1, nc + 1):
        fi0 = 2 * I - 1 if cy else I
        for J in range(1, mc + 1):
            fj0 = 2 * J - 1 if cx else J
            uniform = shortcut
            if shortcut:
                for a_ in range(fi0 - 2, fi0 + 3):
                    for b_ in range(fj0 - 2, fj0 + 3):
                        if (a_ < 0 or b_ < 0 or a_ >= uni.shape[0] or b_ >= uni.shape[1]
                                or not uni[a_, b_]):
                            uniform = False
                            break
                    if not uniform:
                        break
            if uniform:
                for k in range(9):
                    Sc[I, J, k] = ref_out[k]
                unic[I, J] = 1
                actc[I, J] = 1
                continue
            unic[I, J] = 0
            any_act = _galerkin_point(act, S, diag, five, acc, fi0, fj0, cy, cx)
            if any_act and acc[4] > 1e-12:
                actc[I, J] = 1
                for k in range(9):
                    Sc[I, J, k] = acc[k]
            else:
                actc[I, J] = 0
                for k in range(9):
                    Sc[I, J, k] = 0.0
                Sc[I, J, 4] = 1.0
    # couplings toward inactive points are exactly zero; the upper half mirrors the lower half
    for I in range(1, nc + 1):
        for J in range(1, mc + 1):
            if actc[I, J]:
                for k in range(4):
                    di = k // 3 - 1
                    dj = k % 3 - 1
                    if actc[I + di, J + dj]:
                        Sc[I, J, k] = Sc[I + di, J + dj, 8 - k]
                    else:
                        Sc[I, J, k] = 0.0
                for k in range(5, 9):
                    if not actc[I + k // 3 - 1, J + k % 3 - 1]:
                        Sc[I, J, k] = 0.0


@njit(cache=True)
def _cholesky_psd(A):
    """Cholesky factor of a symmetric positive semi-definite matrix, dropping (zeroing) every
    column whose pivot vanishes: the factor of A with those unknowns fixed at 0, which solves
    A x = b for consistent b also when A is singular (free boundary, lambda = 0). A plain loop,
    so that no BLAS threads compete with the solver for the CPU."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if d <= 1e-9 * A[j, j] or d <= 0.0:
            continue
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    return L


@njit(cache=True)
def _cholesky_solve(L, ii, jj, b, x):
    """x[ii, jj] = (L L^T)^+ b[ii, jj] with the dropped unknowns at 0."""
    n = L.shape[0]
    y = np.zeros(n)
    for a in range(n):
        if L[a, a] == 0.0:
            continue
        v = b[ii[a], jj[a]]
        for c in range(a):
            v -= L[a, c] * y[c]
        y[a] = v / L[a, a]
    for a in range(n - 1, -1, -1):
        if L[a, a] == 0.0:
            y[a] = 0.0
            continue
        v = y[a]
        for c in range(a + 1, n):
            v -= L[c, a] * y[c]
        y[a] = v / L[a, a]
    for a in range(n):
        x[ii[a], jj[a]] = y[a]


def _inverse_diagonal(act, d):
    out = np.zeros(act.shape)
    np.divide(1.0, d, out=out, where=act > 0)
    return out


#: a grid is swept in row bands when it has this many active points a band: 2 or 4 bands, by
#: the grid alone and never by the number of threads, so that a solve's bytes are the same on
#: every machine
BAND_POINTS = 16384


def _row_parts(counts, bands=None):
    """Row bands of a grid for Gauss-Seidel sweeps that run side by side.

    ``counts[i]``: active points in row i of the ghost-framed grid. The interior rows are cut
    into bands of about equal active points, separated by single rows; a band's rows touch no
    other band's (the 5- and 9-point stencils reach one row), so the bands can be swept at the
    same time, and then the separators. That is Gauss-Seidel in another order of the points:
    as good a smoother, and its reverse order (separators first) keeps the V-cycle symmetric.

    Returns ``lo, hi, seps``: band p holds rows lo[p] <= i < hi[p]; separator q is row seps[q]
    = hi[q] = lo[q + 1] - 1. One band (no separator) for small grids; ``bands`` forces a count.
    """
    n = len(counts) - 2
    total = int(counts.sum())
    if bands is None:
        bands = 4 if total >= 4 * BAND_POINTS else 2 if total >= 2 * BAND_POINTS else 1
    while bands > 1:
        cum = np.cumsum(counts)
        seps = [int(np.searchsorted(cum, total * q / bands)) for q in range(1, bands)]
        # every band keeps at least 3 rows
        edges = [0] + seps + [n + 1]
        if all(b - a >= 4 for a, b in zip(edges[:-1], edges[1:])):
            break
        bands //= 2
    if bands <= 1:
        return np.array([1]), np.array([n + 1]), np.zeros(0, np.int64)
    seps = np.array(seps, np.int64)
    lo = np.concatenate(([1], seps + 1))
    hi = np.concatenate((seps, [n + 1]))
    return lo, hi, seps


def _even_rows(n, bands):
    """Bounds 1 = rows[0] < ... < rows[bands] = n + 1 of equal row bands (for the pointwise
    steps, whose results do not depend on them)."""
    return np.linspace(1, n + 1, bands + 1).astype(np.int64)


def _level0_parts(segs, n, lo, hi, seps):
    """The segment ranges of the level-0 bands and separators (see :func:`_gs0_forward`)."""
    start = np.searchsorted(segs[:, 0], np.arange(n + 3)).astype(np.int64)
    k = len(lo)
    part = np.empty((k, 4), np.int64)
    for p in range(k):
        ra = lo[p] + 1 if p > 0 else lo[p]
        rb = hi[p] - 1 if p < k - 1 else hi[p]
        part[p] = start[lo[p]], start[hi[p]], start[ra], start[max(ra, rb)]
    sep = np.empty((len(seps), 4), np.int64)
    for q, s in enumerate(seps):
        sep[q] = start[s], start[s + 1], start[s - 1], start[s + 2]
    return part, sep


class _Level:
    __slots__ = ("act", "diag", "idiag", "S", "uni", "ref", "cy", "cx", "x", "b", "r", "lo",
                 "hi", "seps", "rows")


def _coarse_size(n, coarsen):
    return (n + 1) // 2 if coarsen else n


class Multigrid:
    """A geometric multigrid V-cycle for ``(L + lambda^2 I)`` on a masked grid.

    ``act`` and ``diag`` are the level-0 arrays with ghost frames, interior sizes odd along each
    coarsened axis (pad with inactive points); ``d0`` is the diagonal of interior pixels.
    ``cycle(b, out)`` writes an approximate solution of A x = b (zero at inactive points) to
    ``out``; it is a symmetric positive (semi-)definite operator, so it serves as a
    preconditioner for conjugate gradients. Coarse stencils are stored in ``dtype``.

    Each level is smoothed in row bands side by side (:func:`_row_parts`), 2 or 4 by the
    level's size; ``bands`` forces the count on every level with rows enough (for tests).
    """

    COARSEST = 600

    def __init__(self, act, diag, nu=1, d0=4.0, dtype=np.float32, bands=None):
        self.nu = nu
        self.levels = []
        lev = _Level()
        lev.act, lev.diag, lev.S = act, diag, None
        lev.uni = ((act > 0) & (diag == d0)).view(np.uint8)  # as the coarse levels' flags
        lev.ref = np.array([0, -1, 0, -1, d0, -1, 0, -1, 0], np.float64)
        self.levels.append(lev)
        n, m = act.shape[0] - 2, act.shape[1] - 2
        while n * m > self.COARSEST and (n > 3 or m > 3):
            cy, cx = n > 3, m > 3
            nc, mc = _coarse_size(n, cy), _coarse_size(m, cx)
            # keep interior sizes odd along axes that will be coarsened again
            nca = nc + 1 if (nc > 3 and nc % 2 == 0) else nc
            mca = mc + 1 if (mc > 3 and mc % 2 == 0) else mc
            new = _Level()
            new.act = ghost(nca, mca, np.uint8)
            new.uni = ghost(nca, mca, np.uint8)
            new.S = np.empty((nca + 2, mca + 2, 9), dtype)  # read at active points only
            new.ref = np.zeros(9)
            new.diag = None
            prev = self.levels[-1]
            # the whole (C-contiguous) coarse arrays and the size to fill: one compiled version
            if prev.S is None:
                _galerkin(prev.act, np.zeros((1, 1, 9), dtype), prev.diag, True, prev.uni,
                          prev.ref, new.act, new.S, new.uni, new.ref, cy, cx, nc, mc)
            else:
                _galerkin(prev.act, prev.S, np.zeros((1, 1)), False, prev.uni, prev.ref,
                          new.act, new.S, new.uni, new.ref, cy, cx, nc, mc)
            prev.cy, prev.cx = cy, cx
            self.levels.append(new)
            n, m = nca, mca
        for lev in self.levels:
            counts = lev.act.sum(axis=1, dtype=np.int64)
            lev.lo, lev.hi, lev.seps = _row_parts(counts, bands)
            lev.rows = _even_rows(lev.act.shape[0] - 2, len(lev.lo))
        for lev in self.levels[1:]:
            shape = lev.act.shape
            # x is cleared by every cycle, b fully written by the restriction; r needs its frame
            lev.x, lev.b, lev.r = np.empty(shape), np.empty(shape), np.zeros(shape)
            lev.idiag = _inverse_diagonal(lev.act, lev.S[..., 4])
        self.levels[0].idiag = _inverse_diagonal(act, diag)
        self.segs = _segments(act)
        lev = self.levels[0]
        self.part, self.sep = _level0_parts(self.segs, act.shape[0] - 2, lev.lo, lev.hi,
                                            lev.seps)
        # the conjugate gradients' sums run over fixed pieces of the segments
        self.chunks = np.linspace(0, len(self.segs), 9).astype(np.int64)
        lev.x = None
        lev.r = np.zeros(lev.act.shape)
        self.work = []  # the conjugate gradients' vectors, kept with the hierarchy
        self._coarsest_setup()

    def _coarsest_setup(self):
        lev = self.levels[-1]
        act = lev.act.astype(bool)
        idx = -np.ones(act.shape, np.int64)
        ii, jj = np.nonzero(act)
        k = len(ii)
        idx[ii, jj] = np.arange(k)
        A = np.zeros((k, k))
        if lev.S is None:
            A[np.arange(k), np.arange(k)] = lev.diag[ii, jj]
            for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                t = idx[ii + di, jj + dj]
                ok = t >= 0
                A[np.arange(k)[ok], t[ok]] = -1.0
        else:
            for kk in range(9):
                di, dj = kk // 3 - 1, kk % 3 - 1
                t = idx[ii + di, jj + dj]
                ok = t >= 0
                A[np.arange(k)[ok], t[ok]] += lev.S[ii, jj, kk][ok]
        self.coarse_L = _cholesky_psd(0.5 * (A + A.T))
        self.coarse_ij = (ii, jj)

    def _smooth(self, lev, x, b, forward):
        for _ in range(self.nu):
            _gs9_bands(lev.act, lev.idiag, lev.S, x, b, forward, lev.lo, lev.hi, lev.seps)

    def _vcycle(self, level, x, b):
        lev = self.levels[level]
        if level == len(self.levels) - 1:
            ii, jj = self.coarse_ij
            _cholesky_solve(self.coarse_L, ii, jj, b, x)
            return
        nxt = self.levels[level + 1]
        if level == 0:
            # x is cleared by the first sweep; the last one also leaves the residual
            for k in range(self.nu):
                _gs0_forward(self.segs, self.part, self.sep, lev.idiag, lev.diag, x, b, lev.r,
                             k == 0, k == self.nu - 1)
        else:
            self._smooth(lev, x, b, True)
            _residual9_bands(lev.act, lev.S, x, b, lev.r, lev.rows)
        _restrict_bands(nxt.act, lev.r, nxt.b, lev.cy, lev.cx, nxt.rows)
        nxt.x[...] = 0.0
        self._vcycle(level + 1, nxt.x, nxt.b)
        if level == 0:
            for k in range(self.nu):
                _gs0_backward(self.segs, self.part, self.sep, lev.idiag, x, b, nxt.x, lev.cy,
                              lev.cx, k == 0)
        else:
            _prolong_bands(lev.act, nxt.x, x, lev.cy, lev.cx, lev.rows)
            self._smooth(lev, x, b, False)

    def nbytes(self) -> int:
        """The memory the hierarchy holds (its arrays and those it refers to)."""
        total = self.segs.nbytes + self.coarse_L.nbytes + sum(a.nbytes for a in self.work)
        total += self.part.nbytes + self.sep.nbytes + self.chunks.nbytes
        total += sum(a.nbytes for a in self.coarse_ij)
        for lev in self.levels:
            for name in _Level.__slots__:
                a = getattr(lev, name, None)
                if isinstance(a, np.ndarray):
                    total += a.nbytes
        return total

    def cycle(self, b, out):
        """out = V b (out is zero at inactive points on entry and stays so; its values at
        active points are not read)."""
        self._vcycle(0, out, b)
        return out
