"""The series of the bilateral filter's range kernel, and its factorisation into blurs.

For unit vectors ``|N(p)-N(q)|^2 = 2 - 2 N(p).N(q)``, so the range weight of the filter
(docs/nodes.md) is, up to a constant that the normalisation removes, ``f(x) = exp(s (x - 1))``
with ``x = N(p).N(q)`` in [-1, 1] and ``s = 1 / sigma_s^2``. With the paper's sigma_s = 0.9 this
kernel is wide and smooth, so a Chebyshev interpolant ``P`` of low degree K matches it within
``err = max |P - f|`` (:func:`series_degree`: 5.6e-5 at K = 5; narrower kernels need more, K =
6, 9, 14 at sigma_s = 0.7, 0.5, 0.3). Then, on the sphere,

    q_j P(p.q) = sum_{b, c} M[j, b, c] B_b(q) C_c(p)

with B the monomials of degree <= K+1 restricted to the sphere ((K+2)^2 of them, because
x^2 + y^2 + z^2 = 1 makes the powers of z past 1 redundant) and C those of degree <= K
((K+1)^2). So the filter's sum at p is the Gaussian blurs of the images B_b(N) (times the
foreground mask), times M, contracted with C(N(p)): the only approximation left is P ~ f, and
the window's Gaussian is exactly separable (nodes/blur.py). M is found by least squares on
random unit samples; the identity is exact, so the residual is rounding only (it is checked).

M is block-sparse by the parities of the monomials' exponents (the kernel is even in each
coordinate of p and q together): :func:`parity_groups` splits it into groups of B monomials
(8 groups of 3 to 10 at K = 5) whose blurred channels, times the group's block of M, times the
C monomials of a pixel's own normal, are the group's whole share of the result at that pixel.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.polynomial import chebyshev as C

#: Largest absolute error of the series against exp(s (x - 1)) on [-1, 1]: K = 5 at sigma_s 0.9,
#: whose error bound flags few pixels for the exact sum at any window (``cost``).
SERIES_TOL = 1e-4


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


def factors(powers, exps):
    """The powers whose product is the monomial x^a y^b z^c (``exps``; ``powers[i][k]`` =
    v_i^k), in the order x, y, z; none for the constant monomial."""
    return [powers[i][e] for i, e in enumerate(exps) if e]


def product(terms, out):
    """The product of two or three arrays ``terms`` (:func:`factors`), left to right, into
    ``out``."""
    np.multiply(terms[0], terms[1], out=out)
    if len(terms) == 3:
        out *= terms[2]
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
        terms = factors(pw, e)
        if not terms:
            out[n] = 1.0
        elif len(terms) == 1:
            out[n] = terms[0]
        else:
            product(terms, out[n])
    return out


@functools.lru_cache(maxsize=16)
def _series_tensor_cached(coeffs: tuple):
    """:func:`_series_tensor` of the coefficients ``coeffs``, read-only, kept per process."""
    from threadpoolctl import threadpool_limits

    # small least-squares problems: BLAS's threads only cost here (most in a new process or
    # on a busy machine)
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


class ParityGroup:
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
def parity_groups(coeffs: tuple):
    """M of the series of power coefficients ``coeffs`` (:func:`series_degree`'s, as a tuple of
    floats) split into its parity blocks: ([ParityGroup], index of the constant monomial in the
    last group).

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
        groups.append(ParityGroup([eb[b] for b in rows], mat, [ec[c] for c in cs], js))
    if (nonzero & ~covered).any():
        raise RuntimeError("the series tensor is not block-sparse by parity")
    return groups, groups[-1].exps.index((0, 0, 0))
