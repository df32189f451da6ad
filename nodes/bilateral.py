"""The bilateral filter on normal images and the decomposition into base and detail layers.

The filter is the paper's bilateral filter for normal images (section 4.1, the unnumbered
equation before equation (nfilter)), exactly as SPEC section 3 fixes it::

    N_S(p) = normalize( sum_q N(q) exp(-|p-q|^2 / 2 sigma_c^2) exp(-|N(p)-N(q)|^2 / 2 sigma_s^2) )

over the foreground pixels q of the square window ``|p-q|_inf <= ceil(3 sigma_c)``, clipped at the
image border, for foreground p only.

How it is made fast (and why this way)
--------------------------------------
For unit vectors ``|N(p)-N(q)|^2 = 2 - 2 N(p).N(q)``, so the range weight is, up to a constant
that the normalisation removes, ``f(x) = exp(s (x - 1))`` with ``x = N(p).N(q)`` in [-1, 1] and
``s = 1 / sigma_s^2``. With the paper's sigma_s = 0.9 this kernel is very wide and smooth, so a
Chebyshev polynomial ``P`` of low degree K matches it to ~1e-4 on the whole interval. Then

    q_j P(p.q) = sum_{b, c} M[j, b, c] B_b(q) C_c(p)

with B the polynomials of degree <= K+1 restricted to the sphere ((K+2)^2 of them, because
x^2 + y^2 + z^2 = 1 makes higher powers of z redundant) and C those of degree <= K ((K+1)^2).
The filter becomes (K+2)^2 Gaussian blurs of the images B_b(N) (times the foreground mask), a
small matrix product and a contraction with C(N(p)) per pixel. The square (L-inf) window makes
the truncated Gaussian exactly separable, so each blur is a row pass and a column pass of
2r+1 taps with zero borders (= the window clipped at the border; ``nodes/blur.py``): the only
approximation left is P ~ f.

M is block-sparse by the parities of the monomials' exponents (8 parity groups of 3 to 10 B
monomials at K = 5), and within a group each C monomial feeds one output coordinate only. So the
filter runs one group at a time: the group's monomials are blurred into one reused buffer,
multiplied by the group's block of M, each column by its C monomial of the pixel's own normal,
and summed into the result (``_contract_kernel``, per pixel). Nothing else is kept, so the
working set is a few images (about 90 MB at 1024^2 instead of the 200 MB of all 49 blurred
channels, allocated afresh on every call): in a new process every fresh megabyte costs about 1
ms of page faults here (the buffers are lent by ``nodes/scratch.py``, so that a long-lived
process such as the studio touches the same pages on every call). The series loads three small
serial kernels (the two blur passes and the contraction: about 15 ms from numba's cache in a
process that has loaded numba; the exact sums of flagged pixels use a fourth past ``FEW_TERMS``
terms). The groups are blurred in rounds (two groups of 3 channels share one, so that every
round has 6 channels at K = 4) into three buffers, as tasks that wait only for what they need
(``_run_tasks``): a round is contracted by one thread once its blurs and the round before are
done, while the other thread blurs up to two rounds ahead, so neither waits at the end of a
round for the other's last blur (rounds with a barrier between them left a thread idle 0.03 to
0.11 s a filter on the lion and the sample scene; without it the split and the smooth edit of a
sigma_c change in a warm session took 3 to 13% less). Every blur is computed whole by one
thread; the contraction of a round by one thread too, except the last round's, whose blocks the
threads share (every pixel's groups in the same order). A blurred pixel has the same float in
whatever region it is blurred (``nodes/blur.py``) and the contraction of a pixel depends on no
other, so one thread or two, strips of rows (for pictures too large for one) and the bands below
give the same bytes (the lion at sigma_c 15 in 1, 2, 3 and 6 strips, with and without bands, on
one and two threads: identical). The elementwise steps before and after (the input's lengths,
the unit normals, the error bounds, the normalisation) run on two halves of the rows at once.

Every pixel also gets a guaranteed bound on the series' error: the error vector is at most
``err * sum_q G(p-q)`` (err = max |P - f|, and the blurred constant channel is that sum), so the
angle error is at most ``err * sum G / |sum|``. Pixels where this may exceed ``CHECK_DEG`` (weights
that nearly cancel, e.g. a back-facing outlier among its neighbours) are recomputed with the
exact sum. The result is within ``CHECK_DEG`` = 0.08 degree of the definition everywhere, plus
float32 rounding (about 1e-6 of the sums' size, i.e. well under 0.001 degree: the SPEC's 0.1
degree keeps a margin of 0.02). The threshold was 0.05 degree first; at 0.08 the pixels to
recompute at K = 4 and sigma_c 6.2 (the studio's value) are 4 to 700 times fewer: 1024^2
renders of the lion 5,455 -> 500 and of the sample scene 8,992 -> 13, the shared owl, human
and cat maps 1,843 -> 250, 4,479 -> 924 and 1,724 -> 7.

Choice of the degree, measured on the shared normal maps (owl, human, cat; sigma_c 1 to 30,
sigma_s 0.9): the series alone deviates from brute force by up to 8 degrees at K = 3, up to
1.2 degrees at K = 4 (a back-facing pixel of the owl, sigma_c 3; 0.02-0.2 elsewhere) and up to
0.06 degrees at K = 5 (that same pixel); with the bound's recomputation at 0.05 degree the
maximum was 0.021 degrees. With that bound, K = 4 must recompute up to 37,000 pixels (human, sigma_c 30: 4.5 s of
exact sums) against at most 14 at K = 5, so K = 5 (49 blurs, err 5.6e-5) is the default:
``SERIES_TOL``. For windows up to ``SMALL_WINDOW`` (sigma_c <= 8)
the exact recomputation is cheap (at most 49^2 terms a pixel; owl, human and cat at sigma_c 3
flag 385 to 2,114 pixels at K = 4, about 10 ms) and K = 4 saves 13 of the 49 blurs.

With the 0.08 degree threshold K = 4 pays for larger windows too on most pictures (at sigma_c
15: no pixel to recompute on the benchmark's two inputs, 416 on the sample scene at 1024^2)
but not on all (1,496 on the lion at 1024^2, 1,678 on the human at 512^2, at about 125 us each
against 13 blurs of 12.8 ms a megapixel). So for windows past ``SMALL_WINDOW`` (in ``auto``)
the filter first runs K = 4 on the picture shrunk 4 times (sigma_c too), about 15 to 30 ms at
1024^2, counts the pixels it would recompute, and takes K = 4 when that count (x 16, x a margin
of 3: the shrunk picture shows 1 to 10 times fewer) costs less than the blurs it saves and
stays within ``FEW_PIXELS``. On the shared maps and renders at sigma_c 12 and 15 this picks K =
4 everywhere except the lion, the human and (at 15) the reading; a wrong guess only costs time.
Measured side by side in one process (load 3.5, medians): the textured disc at sigma_c 15
0.94 s CPU (0.62 s wall) instead of 1.20 s (0.77 s), the benchmark input 0.59 s instead of
0.79 s CPU, the sample scene at sigma_c 12 (edit_region's smooth edit) 0.40 s instead of 0.52 s.

Only where the foreground can be reached: the crop is the foreground's bounding box, but a
silhouette such as the lion's leaves half of it empty (41% of the 1655 x 1024 picture is
foreground, 50% of the crop). So the blurs go by bands (``_band_layout``): the horizontal pass
of each band of ``BAND_ROWS`` rows only on the columns within the window radius of that band's
foreground (zero elsewhere), the vertical pass of each band of ``BAND_COLS`` columns only at its
runs of foreground rows (reading their halo), and the contraction on those runs: 0.61 of the
horizontal and 0.70 of the vertical work on the lion at sigma_c 6.2, 0.67 of the pixels to
contract. The column passes of the pieces run on rows of 128 floats, about twice the cost a
pixel of whole rows, so the bands are taken only where they cover at most ``BANDS_PAY`` of the
work (not on the sample scene, 79% foreground); with nodes/blur.py's passes they are about even
with the whole picture on the lion (split 0.27 against 0.26 s, smooth edit 0.42 against 0.41 s,
medians of 8, in one process). Measured with OpenCV's blurs, before nodes/blur.py, with the
studio's two filters on the lion in one warm process, medians of 3 runs, load 2 (tools' times,
wall): bilateral_split at sigma_c 6.2 0.52 -> 0.43 s, edit_region's filter at sigma 12 (on the
split's base) 0.83 -> 0.66 s; the sample scene is unchanged (0.23 and 0.44 s). With the rounds,
the contraction beside the blurs and the elementwise steps on two threads as well, the same two
filters (sigma_c 6.2 to 6.8 and sigma 12 to 12.6, medians of 12 runs alternating with the code
before either change, in one warm process each): with no other work on the machine (load 2 from
these runs themselves) lion 0.41 -> 0.30 s and 0.57 -> 0.38 s (0.98 -> 0.68 s for both), sample
scene 0.18 -> 0.13 s and 0.32 -> 0.25 s (0.50 -> 0.39 s); with another process busy on both
cores (load 3) the second thread is worth little, and what stays is the bands' work: lion 1.37
-> 1.08 s for both, sample scene 0.66 -> 0.65 s. In a new process (the run report of ``relief
run``, bench/bench_bilateral.py's textured disc at sigma_c 15, medians of 6 alternating runs)
the node took 0.59 s instead of 0.65 s.

bench/bench_bilateral.py measures 1024 x 1024 with a silhouette at sigma_c 15, and a textured
disc (63% foreground), also as the node time in the report of ``relief run`` in a fresh process
(what a user sees: the modules it loads included). The grouped evaluation replaced one that kept
all 49 blurred channels (200 MB, freshly allocated on every call) and took the (-) operator's
numba kernel (0.13 s to import numba and 0.28 s to load the kernel in a new process, see
nodes/normal_algebra.py). Measured side by side in one process on the textured disc at load
2-3 (CPU seconds, medians): 1.28 s before, 0.88 s after; in a new process the filter took
0.95-1.0 s instead of 1.1-1.3 s and the (-) 0.04 s instead of 0.43 s.
With every change (grouped evaluation, the 0.08 degree threshold, K = 4 where it pays, the
float32 rotation), a benchmark run at load 3 gave in process 0.62 s at sigma_c 15 (OpenCV
10.3 s, which suffers more from the load; 4.2 s on a quiet machine), and in the run report
0.82 s (benchmark input) and 1.03 s (textured disc). bench/results/bilateral.md holds the
last run on a quiet machine.

The blurs were ``cv2.sepFilter2D`` calls and the contraction numpy calls (BLAS products and
elementwise steps on blocks of 8,192 pixels) until nodes/blur.py's passes and
``_contract_kernel`` replaced them. On the sample scene at 1024^2, in one process (medians of 5,
CPU seconds of the 36 blurs / of the contraction): the split at sigma_c 6.2 0.32 / 0.10 s ->
0.14 / 0.043 s, the smooth edit at sigma 12 (with its shrunk prediction) 0.64 / 0.10 s -> 0.25 /
0.047 s; wall, medians of 8: split 0.23 -> 0.14 s, smooth edit 0.42 -> 0.21 s, and on the lion
0.41 -> 0.27 s and 0.60 -> 0.41 s. The floats change by float32 rounding (another order of the
same sums), within the bound as before.

The other candidate, a bilateral grid over the sphere (range kernel sampled at grid normals,
interpolated in between), was rejected on an error estimate rather than built: linear
interpolation of exp(s p.n) between nodes an angle h apart errs by about h^2 s (1 + s) / 8 of the
weight, i.e. ~10% at h = 30 degrees; reaching the series' 1e-4 needs h of a few degrees, hence
hundreds of nodes and 3 blurs each, against 49 blurs for the series.

For narrower range kernels the degree grows (K = 6, 9, 14 at sigma_s = 0.7, 0.5, 0.3); past
``MAX_DEGREE`` the filter uses the exact sum everywhere, which costs O(r^2) per pixel.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import math
import os
import threading

import numpy as np
from numpy.polynomial import chebyshev as C

from graph.node import Choice, Float, In, Out, declare

from .blur import pass_cols, pass_rows, taps
from .halves import in_halves
from .jit import njit, prange
from .normal_algebra import FG_EPS, ominus
from .scratch import BUFFERS

#: Largest series degree used before switching to the direct sum ((MAX_DEGREE+2)^2 blurs).
MAX_DEGREE = 10
#: Largest absolute error of the series against exp(s (x - 1)) on [-1, 1] (K = 5 at sigma_s 0.9;
#: see the module docstring for the measurements behind it).
SERIES_TOL = 1e-4
#: Windows of radius ceil(3 sigma_c) up to SMALL_WINDOW use the shorter series of
#: SERIES_TOL_SMALL_WINDOW (K = 4 at sigma_s 0.9): there an exact recomputation costs at most
#: 49^2 terms per flagged pixel, cheaper than the 13 blurs it saves.
SMALL_WINDOW = 24
SERIES_TOL_SMALL_WINDOW = 1e-3
#: Pixels whose guaranteed error bound exceeds this angle (degrees) are recomputed exactly
#: (the SPEC allows 0.1 degree; float32 rounding stays far below the 0.02 left).
CHECK_DEG = 0.08


def _is_foreground(length, out=None):
    """The foreground rule of the operators (``normal_algebra.FG_EPS``) on vector lengths:
    longer than FG_EPS and finite (non-finite vectors are background)."""
    return np.logical_and(np.isfinite(length), length > FG_EPS, out=out)


def _lengths(n, length, fg, r0, r1) -> None:
    """Rows [r0, r1) of the lengths of the vectors ``n`` (H x W x 3 float32), (x^2 + y^2) + z^2
    then the root, into ``length``, and :func:`_is_foreground` of them into ``fg``."""
    part = length[r0:r1]
    np.multiply(n[r0:r1, :, 0], n[r0:r1, :, 0], out=part)
    part += n[r0:r1, :, 1] * n[r0:r1, :, 1]
    part += n[r0:r1, :, 2] * n[r0:r1, :, 2]
    np.sqrt(part, out=part)
    _is_foreground(part, out=fg[r0:r1])


def _foreground(normals: np.ndarray):
    """(unit normals channel-first, 3 x H x W float32, zero on the background; foreground mask),
    as :func:`bilateral_filter` makes them."""
    n = np.asarray(normals, dtype=np.float32)
    length = np.empty(n.shape[:2], np.float32)
    fg = np.empty(n.shape[:2], bool)
    _by_rows(n.shape[0], functools.partial(_lengths, n, length, fg))
    unit = np.zeros((3,) + n.shape[:2], np.float32)
    for j in range(3):
        np.divide(n[..., j], length, out=unit[j], where=fg)
    return unit, fg


def series_degree(sigma_s: float, tol: float | None = None) -> tuple[int, np.ndarray, float]:
    """Smallest Chebyshev degree K whose interpolant of exp(s (x-1)) on [-1, 1] has max error
    <= ``tol`` (default ``SERIES_TOL``); returns (K, power-series coefficients a_0..a_K, max
    error)."""
    tol = SERIES_TOL if tol is None else tol
    s = 1.0 / sigma_s ** 2
    xs = np.linspace(-1.0, 1.0, 2001)
    target = np.exp(s * (xs - 1.0))
    for k in range(0, 64):
        cheb = C.chebinterpolate(lambda x: np.exp(s * (x - 1.0)), k)
        err = float(np.max(np.abs(C.chebval(xs, cheb) - target)))
        if err <= tol:
            return k, C.cheb2poly(cheb), err
    return 64, C.cheb2poly(cheb), err


def _sphere_exponents(degree: int) -> list[tuple[int, int, int]]:
    """Exponents (a, b, c) of x^a y^b z^c with c <= 1 and a+b+c <= degree: a basis of the
    polynomials of that degree restricted to the unit sphere ((degree+1)^2 of them)."""
    out = []
    for d in range(degree + 1):
        for c in (0, 1):
            for a in range(d - c, -1, -1):
                b = d - c - a
                if b >= 0:
                    out.append((a, b, c))
    return out


def _factors(powers, exps):
    """The powers whose product is the monomial x^a y^b z^c (``exps``; ``powers[i][k]`` =
    v_i^k), in the order x, y, z; none for the constant monomial."""
    return [powers[i][e] for i, e in enumerate(exps) if e]


def _product(factors, out):
    """The product of two or three ``factors``, left to right, into ``out``."""
    np.multiply(factors[0], factors[1], out=out)
    if len(factors) == 3:
        out *= factors[2]
    return out


def _eval_basis(v: np.ndarray, exps, out: np.ndarray | None = None) -> np.ndarray:
    """Monomials x^a y^b z^c of ``v`` (3 x ...) channel-first: len(exps) x ..."""
    top = max(max(e) for e in exps)
    pw = []
    for i in range(3):
        p = [None, v[i]]
        for k in range(2, top + 1):
            p.append(p[-1] * v[i])
        pw.append(p)
    if out is None:
        out = np.empty((len(exps),) + v.shape[1:], dtype=v.dtype)
    for n, e in enumerate(exps):
        terms = _factors(pw, e)
        if not terms:
            out[n] = 1.0
        elif len(terms) == 1:
            out[n] = terms[0]
        else:
            _product(terms, out[n])
    return out


@functools.lru_cache(maxsize=16)
def _series_tensor_cached(coeffs: tuple):
    from threadpoolctl import threadpool_limits

    # small least-squares problems: BLAS's threads only cost here (0.17 s against 0.012 s for
    # the first one in a new process, up to 0.8 s on a busy machine)
    with threadpool_limits(1, user_api="blas"):
        m, eb, ec = _series_tensor(np.array(coeffs))
    m.setflags(write=False)
    return m, eb, ec


def _series_tensor(coeffs: np.ndarray):
    """M (n_B x 3 n_C) with q_j P(p.q) = sum_{b,c} M[b, j*n_C + c] B_b(q) C_c(p) on the sphere.

    Found by least squares on random unit samples: the identity is exact (the left side lies in
    the span), so the residual is rounding only; it is checked."""
    k = len(coeffs) - 1
    eb, ec = _sphere_exponents(k + 1), _sphere_exponents(k)
    rng = np.random.default_rng(12345)
    n = 4 * len(eb) + 64
    ps = rng.normal(size=(n, 3))
    ps /= np.linalg.norm(ps, axis=1, keepdims=True)
    qs = rng.normal(size=(n, 3))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    bq, cp = _eval_basis(qs.T, eb).T, _eval_basis(ps.T, ec).T
    poly = np.polynomial.polynomial.polyval(qs @ ps.T, coeffs)  # n_q x n_p
    bq_pinv, cp_pinv = np.linalg.pinv(bq), np.linalg.pinv(cp)
    blocks = []
    for j in range(3):
        t = qs[:, j:j + 1] * poly
        m = bq_pinv @ t @ cp_pinv.T  # n_B x n_C
        resid = np.max(np.abs(bq @ m @ cp.T - t))
        if resid > 1e-6 * max(1.0, np.max(np.abs(t))):
            raise RuntimeError(f"series factorisation failed (residual {resid:g})")
        blocks.append(m)
    return np.concatenate(blocks, axis=1), eb, ec


def _kernel(sigma_c: float) -> tuple[np.ndarray, int]:
    """The whole truncated Gaussian (2r + 1 float32 taps) of :func:`blur.taps`, and r."""
    half, r = taps(sigma_c)
    return np.concatenate([half[:0:-1], half]), r


class _Group:
    """One parity group of the B monomials and its block of M.

    ``exps``: the group's B monomials; ``mat``: (columns x len(exps)) float32, the block of M
    transposed; ``col_j``: which output coordinate j each column adds to. The C monomial of a
    column is an even factor (x^col_x y^col_y, even powers) times the odd factor ``odd_xyz[j]``
    of its coordinate j (x, y and z to the powers 0 or 1: every C monomial that feeds j in one
    group has the same parities), so the odd factor multiplies each coordinate's sum once
    instead of every column."""

    def __init__(self, exps, mat, cexps, js):
        self.exps = exps
        self.mat = mat
        odds = [None] * 3
        for (a, b, c), j in zip(cexps, js):
            odd = (a % 2, b % 2, c)
            if odds[j] not in (None, odd):
                raise RuntimeError("the series tensor is not block-sparse by parity")
            odds[j] = odd
        self.col_j = np.ascontiguousarray(js, dtype=np.int64)
        self.col_x = np.array([a - a % 2 for a, _, _ in cexps], np.int64)
        self.col_y = np.array([b - b % 2 for _, b, _ in cexps], np.int64)
        self.odd_xyz = np.array([o or (0, 0, 0) for o in odds], np.int64)


@functools.lru_cache(maxsize=16)
def _parity_groups(coeffs: tuple):
    """M split into its parity blocks: ([_Group], index of the constant monomial in the last
    group).

    M[b, j nc + c] is nonzero only where the monomial B_b has the parities of C_c times the
    coordinate j (the kernel is even in each coordinate of p and q together). So grouping the B
    monomials by the parities of their exponents makes M block-sparse (about 11% of its entries
    are nonzero at degree 5), and within a group each C monomial belongs to one coordinate j
    only: a group's blurred channels, times its block, times the C monomials of each pixel's
    own normal, summed by coordinate, is that group's whole share of the result. The group
    that holds the constant monomial (whose blurred channel gives the error bound) comes last.
    """
    m, eb, ec = _series_tensor_cached(coeffs)
    nc = len(ec)
    nonzero = np.abs(m) > 1e-12 * np.abs(m).max()
    parts: dict = {}
    for b, e in enumerate(eb):
        parts.setdefault((e[0] % 2, e[1] % 2, e[2] % 2), []).append(b)
    keys = sorted(parts, key=lambda p: p == (0, 0, 0))
    groups, covered, seen = [], np.zeros_like(nonzero), set()
    for key in keys:
        rows = parts[key]
        cols = np.flatnonzero(nonzero[rows].any(axis=0))
        js, cs = cols // nc, cols % nc
        if len(set(cs.tolist())) != len(cs) or seen & set(cols.tolist()):
            raise RuntimeError("the series tensor is not block-sparse by parity")
        seen |= set(cols.tolist())
        covered[np.ix_(rows, cols)] = True
        mat = np.ascontiguousarray(m[np.ix_(rows, cols)].T, dtype=np.float32)
        groups.append(_Group([eb[b] for b in rows], mat, [ec[c] for c in cs], js))
    if (nonzero & ~covered).any():
        raise RuntimeError("the series tensor is not block-sparse by parity")
    return groups, groups[-1].exps.index((0, 0, 0))


#: Buffers of blurred channels: the threads may blur up to this many rounds minus one ahead of
#: the round being contracted (``_blur_and_contract``).
BUFFERS_OF_ROUNDS = 3
#: Pixels per block of the contraction: the unit the threads share in the last round (a pixel's
#: sums do not depend on the blocks).
CONTRACT_BLOCK = 8192


def _contract(group, blurred, normals, acc, at, blocks) -> None:
    """acc[j, at + t] += sum_{b, c} M[b, j nc + c] blurred[b, t] C_c(p_t) over one parity group,
    for the pixels t of the ``blocks`` ([(a, b)]: a <= t < b), in :func:`_contract_kernel`.

    ``blurred``: the group's channels (len(exps) x n), ``normals``: the (n,) x, y and z of the
    pixels' own normals, ``acc``: (3 x m) float32 (all three C-contiguous)."""
    if not blocks:
        return
    x, y, z = normals
    _contract_kernel(group.mat, group.col_j, group.col_x, group.col_y, group.odd_xyz,
                     blurred, x, y, z, acc, at, np.asarray(blocks, np.int64).reshape(-1, 2))


#: Pixels the compiled contraction takes at a time (its rows of powers and sums stay in the
#: processor's cache).
CONTRACT_RUN = 1024


@njit(cache=True, nogil=True, boundscheck=False)
def _contract_kernel(mat, col_j, col_x, col_y, odd, blurred, x, y, z, acc, at, blocks):
    """The contraction of one parity group (``_Group``'s arrays) on the pixels of ``blocks``,
    ``CONTRACT_RUN`` pixels at a time. Per pixel t and column i of the group's block of M:
    ``s = m_i0 B_0 + (m_i1 B_1 + m_i2 B_2) + ...`` (pairs, in order), times x^a y^b of the
    column's even factor (the powers as products in order, as ``_powers``), summed over the
    columns of each coordinate j in order, times the coordinate's odd factor, added to
    acc[j, at + t]. Nothing depends on the other pixels, so the blocks change no float."""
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


def _workers() -> int:
    """Threads for the filter: two where there are two cores (each blur and each block of the
    contraction is computed whole by one thread, so the result is the same with one)."""
    return 2 if (os.cpu_count() or 1) >= 2 else 1


def _share(pool, jobs, workers):
    """Run the callables ``jobs`` in their order, each whole by whichever of the ``workers``
    threads is free (this one included); a job gets the index of its thread (for its scratch
    buffers). What a job computes does not depend on the thread that runs it. (``_run_tasks``
    with no task waiting for another.)"""
    _run_tasks(pool, [(job, ()) for job in jobs], workers)


#: The blurs skip what cannot reach a foreground pixel: the horizontal pass runs per band of
#: BAND_ROWS rows on the columns within the window radius of that band's foreground, the
#: vertical pass per band of BAND_COLS columns on the runs of rows that hold foreground (with
#: their halo), and the contraction on those runs only.
BAND_ROWS = 64
BAND_COLS = 128
def _band_layout(fg: np.ndarray, r: int):
    """Where the blurs are computed:

    - ``rows``: (b0, b1, c0, c1) per band of ``BAND_ROWS`` rows holding foreground: the
      horizontal pass of those rows is nonzero only within r columns of the band's foreground,
      so it is computed on columns [c0, c1) and is zero elsewhere;
    - ``pieces``: (c0, c1, t, u) per band of ``BAND_COLS`` columns and run of its rows
      [t, u) holding foreground (runs more than 2 r background rows apart are split): every
      foreground pixel lies in one piece, and the vertical pass of a piece needs the
      horizontal pass of its rows and r rows each side only."""
    h, w = fg.shape
    rows = []
    for b0 in range(0, h, BAND_ROWS):
        b1 = min(h, b0 + BAND_ROWS)
        cols = np.flatnonzero(fg[b0:b1].any(axis=0))
        if cols.size:
            c0, c1 = max(0, int(cols[0]) - r), min(w, int(cols[-1]) + r + 1)
            rows.append((b0, b1, c0, c1))
    pieces = []
    for c0 in range(0, w, BAND_COLS):
        c1 = min(w, c0 + BAND_COLS)
        held = np.flatnonzero(fg[:, c0:c1].any(axis=1))
        if not held.size:
            continue
        gaps = np.flatnonzero(np.diff(held) > 2 * r + 1)
        starts = [int(held[0])] + [int(held[g + 1]) for g in gaps]
        ends = [int(held[g]) + 1 for g in gaps] + [int(held[-1]) + 1]
        pieces.extend((c0, c1, t, u) for t, u in zip(starts, ends))
    return rows, pieces


#: The bands are used where the blurs they skip outweigh their cost (the column passes of the
#: pieces run on rows of ``BAND_COLS`` floats, slower a pixel than on whole rows of the picture,
#: and the bands' row passes are zeroed around): where they cover at most this share of the two
#: passes over the whole picture.
BANDS_PAY = 0.8


def _bands_pay(band_rows, pieces, h, w, r) -> bool:
    """Whether the blurs by bands (``_band_layout``) cost less than over the whole picture."""
    across = sum((b1 - b0) * (c1 - c0) for b0, b1, c0, c1 in band_rows)
    down = sum((min(h, u + r) - max(0, t - r)) * (c1 - c0) for c0, c1, t, u in pieces)
    return across + down <= BANDS_PAY * 2 * h * w


def _blur_rounds(groups):
    """The groups in rounds of blurs: consecutive groups whose channels fit the buffer of the
    largest group share one round ([(group, first row in the buffer)] each), so that the two
    threads get whole rounds of 6 channels, not groups of 3 (2 for one thread, 1 for the
    other)."""
    size = max(len(grp.exps) for grp in groups)
    rounds, used = [], size
    for grp in groups:
        if used + len(grp.exps) > size:
            rounds.append([])
            used = 0
        rounds[-1].append((grp, used))
        used += len(grp.exps)
    return rounds


def _series_filter(unit, fg, sigma_c, coeffs, err, progress=None):
    """The series evaluation on channel-first unit normals; returns (accumulated vectors,
    3 x H*W float32, zero where no foreground pixel needs them; flat indices of the pixels
    whose error bound exceeds ``CHECK_DEG``).

    A round of parity groups at a time (``_blur_rounds``): their monomials of the normals are
    blurred (only where they can reach a foreground pixel: ``_band_layout``) into one of
    ``BUFFERS_OF_ROUNDS`` reused buffers, which hold the pieces' pixels and their halo rows
    only, and contracted straight into the result, so the working set is a few images (the
    blurs write into memory already touched: fresh pages cost as much as a blur here). One
    thread contracts a round while the others blur the next ones."""
    _, h, w = unit.shape
    groups, const_idx = _parity_groups(tuple(float(c) for c in coeffs))
    rounds = _blur_rounds(groups)
    const_idx += rounds[-1][-1][1]  # the constant channel's row in the last round
    top = max(max(e) for grp in groups for e in grp.exps)
    g, r = taps(sigma_c)
    acc = np.zeros((3, h * w), np.float32)
    flagged = []
    tol = math.radians(CHECK_DEG)
    workers = _workers()
    band_rows, pieces = _band_layout(fg, r)
    if not _bands_pay(band_rows, pieces, h, w, r):
        band_rows = None
    # strips of rows (with a halo of r rows) bound the memory for large pictures
    rows = _strip_rows(h, w, r, max(len(grp.exps) for grp in groups), top)
    scratch = _Scratch(h, w, r, rows, rounds, top, workers,
                       None if band_rows is None else pieces)
    # the pool: workers - 1 threads besides this one
    with contextlib.ExitStack() as done, \
            concurrent.futures.ThreadPoolExecutor(max(1, workers - 1)) as pool:
        done.callback(scratch.give)  # after the threads have stopped
        for s0 in range(0, h, rows):
            s1 = min(h, s0 + rows)
            if not fg[s0:s1].any():
                if progress is not None:
                    progress.update(len(groups))
                continue
            strip = _Strip(unit, fg, acc, s0, s1, r, top, band_rows, pieces, scratch, pool,
                           workers)
            try:
                _blur_and_contract(strip, rounds, scratch, g, pool, workers, progress)
                last = scratch.blurred[(len(rounds) - 1) % len(scratch.blurred)]
                # the blurred constant channel is still in the buffer: its group is the last
                flagged.extend(_beyond_bounds(strip, acc, fg, last[const_idx], err, tol, pool,
                                              workers))
            finally:
                strip.give()
    flagged = np.sort(np.concatenate(flagged)) if flagged else np.zeros(0, np.int64)
    return acc, flagged


class _Scratch:
    """The buffers one filter reuses for all its strips of ``rows`` output rows (``pieces``:
    ``_band_layout``'s, or None for the blurs over the whole strip):

    - ``powers``: the powers 2..top of the strip's x and y coordinates, halo rows included;
    - ``products``: one per thread, a monomial that is a product of powers;
    - ``blurred``: ``BUFFERS_OF_ROUNDS`` buffers of blurred channels (one round is contracted
      while the next ones are blurred), of the strip's rows or (by bands) of its pieces' own
      pixels (every foreground pixel lies in one piece, so they fit the strip's rows);
    - ``across``: one per thread, the row pass of the strip's rows with the halo rows;
    - ``fg32``: the foreground mask of the strip's rows as floats (the constant monomial)."""

    def __init__(self, h, w, r, rows, rounds, top, workers, pieces):
        hh_max = min(h, rows + 2 * r)
        nb_max = max(len(grp.exps) for batch in rounds for grp, _ in batch)
        self.lent: list = []  # the buffers of BUFFERS these arrays are made of (give())

        def take(*shape):
            return BUFFERS.take(shape, np.float32, self.lent)

        self.powers = take(2, max(top - 1, 0), hh_max, w)
        self.products = take(workers, hh_max, w)
        if pieces is None:
            size = min(h, rows) * w
        else:
            # the pieces' own pixels: each foreground pixel lies in one piece
            size = max(min(sum((u - t) * (c1 - c0) for c0, c1, t, u in pieces),
                           min(h, rows) * w), 1)
        self.blurred = take(min(BUFFERS_OF_ROUNDS, len(rounds)), nb_max, size)
        self.across = take(workers, hh_max, w)
        self.fg32 = take(hh_max, w)

    def give(self) -> None:
        """Give every work array back to ``BUFFERS`` (none of them may be used after)."""
        BUFFERS.give(self.lent)


def _powers(v, out) -> None:
    """out[i, p - 2] = v[i]^p for i = 0, 1 and p = 2, 3, ..., each power the previous one times
    v[i] (``out``: 2 x (top - 1) x ...)."""
    for i in range(2):
        for p in range(2, out.shape[1] + 2):
            prev = v[i] if p == 2 else out[i, p - 3]
            np.multiply(prev, v[i], out=out[i, p - 2])


def _strip_pieces(pieces, s0, s1, h0, h1, r):
    """The pieces (``_band_layout``) within a strip's output rows [s0, s1), whose rows with the
    halo are [h0, h1): (``parts``: per piece, the rows its column pass reads, relative to h0;
    ``keep``: per piece, the range of a buffer of blurred channels that holds its own pixels,
    their rows and columns; the buffer's length). ``parts`` and ``keep`` are in the same order."""
    parts, keep, off = [], [], 0
    for c0, c1, t, u in pieces:
        t, u = max(t, s0), min(u, s1)
        if t >= u:
            continue
        parts.append((max(h0, t - r) - h0, min(h1, u + r) - h0))
        keep.append((off, off + (u - t) * (c1 - c0), t, u, c0, c1))
        off += (u - t) * (c1 - c0)
    return parts, keep, off


def _own_piece(v, own_v, h0, piece, k) -> None:
    """The own normals of one piece's pixels (``_strip_pieces``' ``keep``: range [a, b) of
    ``own_v``, 3 x n, rows [t, u), columns [c0, c1)) from ``v``, the strip's rows from h0."""
    a, b, t, u, c0, c1 = piece
    own_v[:, a:b].reshape(3, u - t, c1 - c0)[:] = v[:, t - h0:u - h0, c0:c1]


class _Strip:
    """One strip of output rows [s0, s1) with its halo rows [h0, h1) (``hh`` of them):
    ``powers[i][k]``, v_i^k (k >= 1) of its normals, halo included; ``parts`` and ``keep``
    (``_strip_pieces``; ``parts`` None for the blurs over the whole strip); ``n_out``, the
    pixels the contraction runs on; ``normals``, their own normals' x, y and z; ``acc``, the
    contraction's sums (a view of the result for a whole strip; ``sums``: the C-contiguous
    array and the offset the contraction writes them at); ``blocks``, the contraction's blocks
    (from the start of each piece)."""

    def __init__(self, unit, fg, acc, s0, s1, r, top, band_rows, pieces, scratch, pool,
                 workers):
        _, h, w = unit.shape
        self.lent: list = []  # the buffers of BUFFERS its own arrays are made of (give())
        self.s0, self.s1 = s0, s1
        self.h0, self.h1 = h0, h1 = max(0, s0 - r), min(h, s1 + r)
        self.hh = hh = h1 - h0
        self.band_rows = band_rows
        v = unit[:, h0:h1]
        pw = scratch.powers
        cuts = [k * hh // workers for k in range(workers + 1)]
        _share(pool, [lambda k, a=a, b=b: _powers(v[:, a:b], pw[:, :, a:b])
                      for a, b in zip(cuts, cuts[1:])], workers)
        self.powers = [[None, v[i]] + [pw[i, p - 2, :hh] for p in range(2, top + 1)]
                       for i in range(2)] + [[None, v[2]]]
        np.copyto(scratch.fg32[:hh], fg[h0:h1])
        if band_rows is None:  # every pixel of the strip's rows
            self.parts, self.keep, self.n_out = None, None, (s1 - s0) * w
            self.normals = [v[i, s0 - h0:s1 - h0].reshape(-1) for i in range(3)]
            self.acc = acc[:, s0 * w:s1 * w]
            self.sums = (acc, s0 * w)  # the contraction's array and offset (C-contiguous)
            ranges = [(0, self.n_out)]
        else:
            scratch.across[:, :hh] = 0.0  # the horizontal passes are zero outside their bands
            self.parts, self.keep, self.n_out = _strip_pieces(pieces, s0, s1, h0, h1, r)
            if self.n_out > scratch.blurred.shape[2]:
                raise RuntimeError("the bands' pieces overflow their buffer")
            # the own normals of the pieces' pixels
            own_v = BUFFERS.take((3, self.n_out), np.float32, self.lent)
            _share(pool, [functools.partial(_own_piece, v, own_v, h0, piece)
                          for piece in self.keep], workers)
            self.normals = list(own_v)
            self.acc = BUFFERS.take((3, self.n_out), np.float32, self.lent)
            self.acc.fill(0.0)
            self.sums = (self.acc, 0)
            ranges = [k[:2] for k in self.keep]
        self.blocks = [(a, min(b, a + CONTRACT_BLOCK)) for a, b in ranges
                       for a in range(a, b, CONTRACT_BLOCK)]

    def give(self) -> None:
        """Give its own work arrays back to ``BUFFERS`` (none of them may be used after)."""
        BUFFERS.give(self.lent)


def _blur_monomial(exps, into, strip, scratch, g, k) -> None:
    """Blur the monomial of exponents ``exps`` of the strip's normals into ``into`` (a row of
    a buffer of blurred channels), with the scratch buffers of thread k: the pieces' own pixels,
    or the strip's rows (``strip.parts`` None). ``g``: the half kernel of :func:`blur.taps`."""
    terms = _factors(strip.powers, exps)
    hh, w = strip.hh, scratch.fg32.shape[1]
    if not terms:
        src = scratch.fg32[:hh]  # the constant monomial, on the foreground only
    elif len(terms) == 1:
        src = terms[0]
    elif strip.parts is None:
        src = _product(terms, scratch.products[k, :hh])
    else:
        src = scratch.products[k]  # the products are needed in the bands only
    mid = scratch.across[k]
    if strip.parts is None:  # the whole strip at once: the row pass with the halo rows
        pass_rows(src, 0, hh, 0, w, g, mid)
        t = strip.s0 - strip.h0
        n = strip.n_out // w
        pass_cols(mid, 0, hh, 0, w, t, t + n, g, into[:strip.n_out].reshape(n, w))
        return
    for b0, b1, c0, c1 in strip.band_rows:
        b0, b1 = max(b0, strip.h0) - strip.h0, min(b1, strip.h0 + hh) - strip.h0
        if b0 >= b1:
            continue
        if len(terms) > 1:
            _product([t[b0:b1, c0:c1] for t in terms], src[b0:b1, c0:c1])
        pass_rows(src, b0, b1, c0, c1, g, mid)
    # the column pass of each piece at its own rows (from its rows with the halo)
    for (i0, i1), (a, b, t, u, c0, c1) in zip(strip.parts, strip.keep):
        pass_cols(mid, i0, i1, c0, c1, t - strip.h0, u - strip.h0, g,
                   into[a:b].reshape(u - t, c1 - c0))


def _blur_jobs(batch, into, strip, scratch, g):
    """One job per channel of a round: blur its monomial into its row of ``into``."""
    return [functools.partial(_blur_monomial, e, into[at + n], strip, scratch, g)
            for grp, at in batch for n, e in enumerate(grp.exps)]


def _contract_round(batch, into, strip, blocks, k) -> None:
    """Contract a round's groups (in their order) on the ``blocks`` into the strip's sums."""
    for grp, at in batch:
        _contract(grp, into[at:at + len(grp.exps)], strip.normals, *strip.sums, blocks)


def _run_tasks(pool, tasks, workers) -> None:
    """Run ``tasks``, [(job, indices of the earlier tasks it waits for)], each ``job(k)`` whole
    by one of the ``workers`` threads (this one included; k is the thread's index, for its
    scratch buffers): a free thread takes the first task of the list that is ready. The first
    error stops further tasks from starting and is raised here once the running ones are
    done. What a task computes does not depend on the thread that runs it."""
    cond = threading.Condition()
    started, done, failed = [False] * len(tasks), [False] * len(tasks), []
    first = [0]  # every task before it has started

    def work(k):
        while True:
            with cond:
                while True:
                    while first[0] < len(tasks) and started[first[0]]:
                        first[0] += 1
                    if failed or first[0] == len(tasks):
                        return
                    i = next((i for i in range(first[0], len(tasks)) if not started[i]
                              and all(done[a] for a in tasks[i][1])), None)
                    if i is not None:
                        break
                    cond.wait()
                started[i] = True
            try:
                tasks[i][0](k)
            except BaseException as exc:  # noqa: BLE001 - raised in the calling thread
                with cond:
                    failed.append(exc)
                    cond.notify_all()
                return
            with cond:
                done[i] = True
                cond.notify_all()

    futures = [pool.submit(work, k) for k in range(1, workers)]
    try:
        work(0)
    finally:
        for f in futures:
            f.result()  # work() raises nothing
    if failed:
        raise failed[0]


def _blur_and_contract(strip, rounds, scratch, g, pool, workers, progress) -> None:
    """The strip's rounds as tasks (``_run_tasks``): the blurs of a round go into one of the
    buffers of blurred channels once the contraction of the round that used it last is done;
    a round is contracted (in the order of the groups, by the same blocks whichever thread it
    is) once its blurs and the round before are, the last round's blocks shared by the
    threads. So no thread waits for the slowest blur of a round while there is work: with
    three buffers the threads blur two rounds ahead. Each blur is computed whole by one
    thread."""
    bufs = scratch.blurred
    tasks, contracted = [], []

    def counted(job, n):
        def run(k):
            job(k)
            if progress is not None:
                progress.update(n)
        return run

    def blurs(i):  # the blurs of round i as tasks; returns their indices
        after = [contracted[i - len(bufs)]] if i >= len(bufs) else []
        first = len(tasks)
        tasks.extend((job, after) for job in
                     _blur_jobs(rounds[i], bufs[i % len(bufs)], strip, scratch, g))
        return list(range(first, len(tasks)))

    blurred = blurs(0)
    for i, batch in enumerate(rounds):
        into = bufs[i % len(bufs)]
        after = blurred + contracted[-1:]
        if i + 1 < len(rounds):
            tasks.append((counted(functools.partial(_contract_round, batch, into, strip,
                                                    strip.blocks), len(batch)), after))
            contracted.append(len(tasks) - 1)
            blurred = blurs(i + 1)
        else:  # nothing left to blur: the last round's blocks are shared
            blocks = strip.blocks
            cuts = [len(blocks) * k // workers for k in range(workers + 1)]
            tasks.extend((functools.partial(_contract_round, batch, into, strip, blocks[a:b]),
                          after) for a, b in zip(cuts, cuts[1:]))
    _run_tasks(pool, tasks, workers)
    if progress is not None:
        progress.update(len(rounds[-1]))


def _beyond_bound(sums, const, fg, err, tol):
    """Where the foreground pixels ``fg`` of the sums ``sums`` (3 x n) may be more than the
    angle ``tol`` (radians) off: the error vector is at most ``err`` times the blurred constant
    channel ``const`` (sum_q G(p-q) fg(q)), so the angle error at most asin(that / |sum|) (the
    1e-6 term covers float32 rounding)."""
    length = np.einsum("jn,jn->n", sums, sums)
    np.sqrt(length, out=length)
    bound = const * np.float32(err)
    bound += np.float32(1e-6) * length
    return fg & ~(bound < np.float32(tol) * length)


def _keep_piece(acc3, strip, const, fg, err, tol, found, x, piece, k) -> None:
    """One piece's sums into the result ``acc3`` (3 x H x W), and into ``found[x]`` the flat
    indices of its pixels beyond the bound (``_beyond_bound``), if any."""
    a, b, t, u, c0, c1 = piece
    part = strip.acc[:, a:b]
    bad = _beyond_bound(part, const[a:b], fg[t:u, c0:c1].ravel(), err, tol)
    if bad.any():
        i, j = np.divmod(np.flatnonzero(bad), c1 - c0)
        found[x] = (i + t) * acc3.shape[2] + j + c0
    acc3[:, t:u, c0:c1] = part.reshape(3, u - t, c1 - c0)


def _beyond_bounds(strip, acc, fg, const, err, tol, pool, workers):
    """The flat indices of the strip's foreground pixels beyond the bound (a list of arrays);
    by bands, the pieces' sums are written into the result ``acc`` (3 x H*W) as well."""
    h, w = fg.shape
    if strip.parts is None:
        bad = _beyond_bound(strip.acc, const[:strip.n_out], fg[strip.s0:strip.s1].ravel(),
                            err, tol)
        return [np.flatnonzero(bad) + strip.s0 * w] if bad.any() else []
    found = [None] * len(strip.keep)
    _share(pool, [functools.partial(_keep_piece, acc.reshape(3, h, w), strip, const, fg, err,
                                    tol, found, x, piece)
                  for x, piece in enumerate(strip.keep)], workers)
    return [f for f in found if f is not None]


def _strip_rows(h, w, r, nb, top):
    """Output rows per strip: two buffers of blurred channels, the powers, the mask and two
    images per thread (for two threads, whatever the machine) of the strip's rows with the
    halo within about 256 MB (the third buffer of ``BUFFERS_OF_ROUNDS`` adds about a quarter)."""
    per_row = 4 * w * (2 * nb + 2 * max(top - 1, 0) + 5)
    return max(1, min(h, int(256e6 // per_row) - 2 * r))


def _by_rows(h: int, job) -> None:
    """job(r0, r1) on the rows [r0, r1) of a picture of h rows, in two halves at once where
    there are two cores (elementwise work: the rows' floats do not depend on it)."""
    in_halves(h, job, least=64)


def _normalise_result(acc, unit, fg, res=None):
    """(H, W, 3) float32 unit vectors of the channel-first sums ``acc`` (3 x H*W), written into
    ``res`` (zero) if given; where the weights cancelled exactly (cannot happen for real data)
    the input is kept."""
    h, w = fg.shape
    if res is None:
        res = np.zeros((h, w, 3), np.float32)
    good = np.empty((h, w), bool)

    def rows(r0, r1):
        part = acc[:, r0 * w:r1 * w]
        length = np.einsum("jn,jn->n", part, part).reshape(r1 - r0, w)
        np.sqrt(length, out=length)
        np.logical_and(fg[r0:r1], (length > 1e-12) & np.isfinite(length), out=good[r0:r1])
        for j in range(3):
            np.divide(part[j].reshape(r1 - r0, w), length, out=res[r0:r1, :, j],
                      where=good[r0:r1])

    _by_rows(h, rows)
    bad = fg & ~good
    if bad.any():
        res[bad] = unit[:, bad].T
    return res


#: The exact sums of a few windows are made with numpy: up to this many terms in all (the
#: pixels times the window's (2r+1)^2), about 25 ms of numpy, which is what loading the
#: compiled kernel costs in a new process once numba's threads are started (23 ms; every
#: recipe's gradient node starts them, which costs about 0.5 s wherever it happens first).
#: The lion scan's 500 windows of sigma_c 6.2 took 0.068 s with numpy against 0.016 s for the
#: kernel warm, its 190 windows of sigma 12 0.026 against 0.008 s.
FEW_TERMS = 300_000


def _direct_sums_few(unit, fg, g, r, inv2s2, pixels):
    """Exact sums of the definition at a few flat pixel indices, one window at a time, with
    numpy (the arguments of :func:`_exact_kernel`: ``unit`` channel-first, ``g`` the float64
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


@njit(parallel=True, cache=True)
def _exact_kernel(unit, fg, g, r, inv2s2, pixels, out):
    """out[t] = the exact sum of the definition at flat pixel ``pixels[t]`` (float64 sums of
    the float32 channel-first unit normals ``unit``), the pixels in parallel."""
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


def _direct_sums(unit, fg, sigma_c, sigma_s, pixels):
    """Exact sums of the definition at the given flat pixel indices (``unit`` channel-first):
    with numpy up to ``FEW_TERMS`` terms, else the compiled kernel, in parallel."""
    g, r = _kernel(sigma_c)
    g = g.astype(np.float64)
    inv2s2 = 1.0 / (2.0 * sigma_s ** 2)
    if pixels.size * (2 * r + 1) ** 2 <= FEW_TERMS:
        return _direct_sums_few(unit, fg, g, r, inv2s2, pixels)
    out = np.zeros((pixels.size, 3), np.float64)
    _exact_kernel(np.ascontiguousarray(unit, dtype=np.float32), np.ascontiguousarray(fg), g, r,
                  inv2s2, pixels.astype(np.int64), out)
    return out


def bilateral_filter(normals: np.ndarray, sigma_c: float = 3.0, sigma_s: float = 0.9,
                     method: str = "auto", progress=None) -> np.ndarray:
    """Bilateral filter of a normal image, N_Sigma in section 4.1 of the paper (the equation
    before equation (nfilter)), as SPEC section 3 defines it.

    Parameters
    ----------
    normals : (H, W, 3) array
        Unit normals, background = zero vector (renormalised internally).
    sigma_c : float
        Spatial (closeness) sigma in pixels; window ``|p-q|_inf <= ceil(3 sigma_c)``.
    sigma_s : float
        Range (similarity) sigma on the Euclidean distance between unit normals.
    method : {"auto", "series", "direct"}
        ``series``: the polynomial expansion into separable blurs (module docstring);
        ``direct``: the exact sum (slow for large sigma_c); ``auto``: series unless
        sigma_s is so small that the series would need more than ``MAX_DEGREE``.
    progress : object with ``update(n)``, optional

    Returns
    -------
    (H, W, 3) float32
        Filtered unit normals; background stays zero.
    """
    if sigma_c <= 0 or sigma_s <= 0:
        raise ValueError("sigma_c and sigma_s must be positive")
    if method not in ("auto", "series", "direct"):
        raise ValueError(f"unknown method {method!r}")
    n = np.asarray(normals, dtype=np.float32)
    length = np.empty(n.shape[:2], np.float32)
    fg = np.empty(n.shape[:2], bool)
    _by_rows(n.shape[0], functools.partial(_lengths, n, length, fg))
    out = np.zeros(fg.shape + (3,), np.float32)
    if not fg.any():
        return out
    # everything outside the foreground's bounding box (grown by the window radius) is
    # background and contributes nothing: filter that crop only
    r = int(math.ceil(3.0 * sigma_c))
    h, w = fg.shape
    rows, cols = np.flatnonzero(fg.any(axis=1)), np.flatnonzero(fg.any(axis=0))
    y0, y1 = max(0, rows[0] - r), min(h, rows[-1] + r + 1)
    x0, x1 = max(0, cols[0] - r), min(w, cols[-1] + r + 1)
    unit = np.zeros((3, y1 - y0, x1 - x0), np.float32)  # ``_foreground`` of the crop
    fg_crop = np.ascontiguousarray(fg[y0:y1, x0:x1])

    def units(r0, r1):
        for j in range(3):
            np.divide(n[y0 + r0:y0 + r1, x0:x1, j], length[y0 + r0:y0 + r1, x0:x1],
                      out=unit[j, r0:r1], where=fg_crop[r0:r1])

    _by_rows(y1 - y0, units)
    _filter(unit, fg_crop, sigma_c, sigma_s, method, progress, out[y0:y1, x0:x1])
    return out


def _degree_for(sigma_s, sigma_c):
    """(K, coefficients, error) for a filter: a shorter series for small windows, where the
    exact recomputation of flagged pixels is cheap (module docstring)."""
    small = math.ceil(3.0 * sigma_c) <= SMALL_WINDOW
    return series_degree(sigma_s, SERIES_TOL_SMALL_WINDOW if small else None)


def _filter(unit, fg, sigma_c, sigma_s, method, progress, out=None):
    """The filter of channel-first unit normals ``unit`` (``_foreground``), into ``out`` (H x W
    x 3, zero) if given; returns it."""
    k, coeffs, err = _degree_for(sigma_s, sigma_c)
    if method == "direct" or (method == "auto" and k > MAX_DEGREE):
        pixels = np.flatnonzero(fg.ravel())
        acc = np.zeros((3, fg.size), np.float32)
        acc[:, pixels] = _direct_sums(unit, fg, sigma_c, sigma_s, pixels).T
        return _normalise_result(acc, unit, fg, out)
    short = series_degree(sigma_s, SERIES_TOL_SMALL_WINDOW)
    if short[0] < k and method == "auto" and _short_series_pays(unit, fg, sigma_c, short, k):
        k, coeffs, err = short
    acc, flagged = _series_filter(unit, fg, sigma_c, coeffs, err, progress)
    if flagged.size:
        acc[:, flagged] = _direct_sums(unit, fg, sigma_c, sigma_s, flagged).T
    return _normalise_result(acc, unit, fg, out)


#: The shorter series for a large window is tried on the picture shrunk this many times (and
#: sigma_c with it), where its pixels to recompute are counted ...
PREDICT_SCALE = 4
#: ... and that count, times PREDICT_SCALE^2, times this margin (the shrunk picture showed 1 to
#: 10 times fewer of them than the full one on the shared maps and renders, most often 2), is
#: the prediction for the full picture.
PREDICT_MARGIN = 3.0
#: Seconds of one term of an exact sum over seconds of one tap of one pixel of a blur (15 ns
#: against 0.14 ns with OpenCV's blurs on an earlier machine; 10.5 ns of CPU on two threads
#: against 0.10 ns on one with nodes/blur.py's, at sigma_c 15 on the lion: 103).
EXACT_OVER_BLUR = 107.0
#: The shorter series is taken only where it is predicted to recompute at most this many
#: pixels (a wrong guess costs time only; this bounds how much).
FEW_PIXELS = 2000


def _short_series_pays(unit, fg, sigma_c, short, k_long) -> bool:
    """Whether the shorter series (``short`` = (K, coefficients, error)) is cheaper than the
    degree ``k_long`` for this picture: it saves (k_long+2)^2 - (K+2)^2 blurs but recomputes
    more pixels exactly, (2r+1)^2 terms each. Their number is predicted from a pass at
    1/``PREDICT_SCALE`` of the size (about 1/50 of the work); a wrong guess costs time, never
    accuracy (every pixel keeps its bound). The prediction must also stay within
    ``FEW_PIXELS``."""
    import cv2

    f = PREDICT_SCALE
    h, w = fg.shape
    if min(h, w) < 16 * f or sigma_c < f:
        return False  # too small to tell; the longer series is cheap here anyway
    size = (w // f, h // f)
    small_fg = cv2.resize(fg.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5
    small = np.stack([cv2.resize(c, size, interpolation=cv2.INTER_AREA) for c in unit])
    length = np.sqrt(np.einsum("jhw,jhw->hw", small, small))
    small_fg &= _is_foreground(length)
    np.divide(small, length, out=small, where=small_fg)
    small[:, ~small_fg] = 0.0
    if not small_fg.any():
        return False
    _, flagged = _series_filter(small, small_fg, sigma_c / f, short[1], short[2])
    predicted = flagged.size * f * f * PREDICT_MARGIN
    r = int(math.ceil(3.0 * sigma_c))
    saved = ((k_long + 2) ** 2 - (short[0] + 2) ** 2) * h * w * (2 * r + 1)
    return predicted <= FEW_PIXELS and predicted * (2 * r + 1) ** 2 * EXACT_OVER_BLUR < saved


def bilateral_split(normals: np.ndarray, sigma_c: float = 3.0, sigma_s: float = 0.9,
                    pre_sigma_c: float = 0.0, pre_sigma_s: float = 0.9, method: str = "auto",
                    progress=None):
    """Decomposition filter D = N (-) N_Sigma, equation (nfilter) of the paper.

    With ``pre_sigma_c > 0`` the input is first denoised, N = N_{sigma_c', sigma_s'}, as the
    paper suggests after equation (ominus). Returns ``(base, detail)``.
    """
    src = np.asarray(normals, dtype=np.float32)
    if pre_sigma_c > 0:
        src = bilateral_filter(src, pre_sigma_c, pre_sigma_s, method, progress)
    base = bilateral_filter(src, sigma_c, sigma_s, method, progress)
    return base, ominus(src, base)


@declare("bilateral_split", version="1",
         inputs=[In("normals", "normals")],
         outputs=[Out("base", "normals", "bilateral-filtered normals (large-scale shape)"),
                  Out("detail", "normals", "normals (-) base (small-scale detail)")],
         params=[Float("sigma_c", 3.0, "spatial sigma in pixels (window ceil(3 sigma_c))",
                       gt=0, le=500),
                 Float("sigma_s", 0.9, "range sigma on the distance between unit normals",
                       ge=0.01, le=100),
                 Float("pre_sigma_c", 0.0, "denoise the input first with this spatial sigma "
                       "(0 = off)", ge=0, le=500),
                 Float("pre_sigma_s", 0.9, "range sigma of the denoising pass", ge=0.01,
                       le=100),
                 Choice("method", "auto", ["auto", "series", "direct"],
                        "series: fast polynomial expansion (within 0.1 deg); direct: exact sum")])
def bilateral_split_node(normals, sigma_c, sigma_s, pre_sigma_c, pre_sigma_s, method, ctx):
    """Split normals into a base layer (bilateral filter) and a detail layer (normals (-) base).
    """
    passes = 2 if pre_sigma_c > 0 else 1
    h, w = normals.shape[:2]
    with ctx.progress(passes * _strip_count(h, w, sigma_s, sigma_c), "bilateral filter") as bar:
        base, detail = bilateral_split(normals, sigma_c, sigma_s, pre_sigma_c, pre_sigma_s,
                                       method, bar)
    return {"base": base, "detail": detail}


def _strip_count(h, w, sigma_s, sigma_c):
    """Progress steps of one filter pass on an h x w picture: one per parity group and strip."""
    k, coeffs, _ = _degree_for(sigma_s, sigma_c)
    if k > MAX_DEGREE:
        return 1
    groups, _ = _parity_groups(tuple(float(c) for c in coeffs))
    top = max(max(e) for grp in groups for e in grp.exps)
    r = int(math.ceil(3.0 * sigma_c))
    rows = _strip_rows(h, w, r, max(len(grp.exps) for grp in groups), top)
    return len(groups) * ((h + rows - 1) // rows)
