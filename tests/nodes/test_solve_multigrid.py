"""The multigrid hierarchy against matrices built from its definition: the coarse operators
are P^T A P for the bilinear interpolation P on the masked grid, the coarsest grid is solved
exactly (also when singular), and the hierarchy counts the memory it holds."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from nodes.solve import system_matrix
from nodes.solve.assembly import assemble_padded
from nodes.solve.multigrid import Multigrid, _cholesky_psd


def _hierarchy(mask, lam, boundary):
    act, diag, _, _ = assemble_padded(np.zeros(mask.shape + (2,)), mask, None, lam, boundary)
    return Multigrid(act, diag, d0=4.0 + lam * lam), act, diag


def level_matrix(lev):
    """The sparse matrix of a 9-point level, unknowns its active points in reading order."""
    on = lev.act > 0
    ci, cj = np.nonzero(on)
    idx = -np.ones(on.shape, np.int64)
    idx[ci, cj] = np.arange(len(ci))
    rows, cols, vals = [], [], []
    for k in range(9):
        t = idx[ci + k // 3 - 1, cj + k % 3 - 1]
        ok = t >= 0
        rows += list(np.nonzero(ok)[0])
        cols += list(t[ok])
        vals += list(lev.S[ci, cj, k][ok].astype(np.float64))
    return sp.csr_matrix((vals, (rows, cols)), shape=(len(ci), len(ci)))


def _interpolation(fine_on, coarse_shape, cy, cx):
    """Bilinear interpolation from the coarse grid (all its interior points) to the active fine
    points: fine index q odd lies on coarse (q + 1) / 2, q even halfway between q / 2 and
    q / 2 + 1 (indices with the ghost frame); an axis not coarsened maps q to q."""
    fi, fj = np.nonzero(fine_on)
    Hc, Wc = coarse_shape

    def weights(q, coarsen):
        if not coarsen:
            return [(q, 1.0)]
        return [((q + 1) // 2, 1.0)] if q % 2 else [(q // 2, 0.5), (q // 2 + 1, 0.5)]

    rows, cols, vals = [], [], []
    for r, (i, j) in enumerate(zip(fi, fj)):
        for I, a in weights(i, cy):
            for J, b in weights(j, cx):
                rows.append(r)
                cols.append(I * Wc + J)
                vals.append(a * b)
    return sp.csr_matrix((vals, (rows, cols)), shape=(len(fi), Hc * Wc))


@pytest.mark.parametrize("boundary,lam", [("zero", 0.0), ("free", 0.3), ("free", 0.0)])
def test_coarse_operators_are_galerkin_products(boundary, lam):
    """Each coarse level's stencils are P^T A P of the level above, its active points those
    with a positive diagonal, exactly symmetric."""
    yy, xx = np.mgrid[0:61, 0:52]
    mask = ((xx - 25) ** 2 + (yy - 30) ** 2 < 24 ** 2) & ~((xx - 30) ** 2 + (yy - 24) ** 2 < 30)
    mask[2:5, 40:51] = True  # a thin component
    mask[55, 3] = True
    mg, act, diag = _hierarchy(mask, lam, boundary)
    assert len(mg.levels) >= 3
    A = system_matrix(act[1:-1, 1:-1] > 0, lam, boundary)
    for lev, nxt in zip(mg.levels[:-1], mg.levels[1:]):
        on = lev.act > 0
        P = _interpolation(on, nxt.act.shape, lev.cy, lev.cx)
        G = (P.T @ A @ P).toarray()
        d = np.diag(G)
        con = nxt.act.ravel() > 0
        assert np.array_equal(con, d > 1e-12)
        Ac = level_matrix(nxt)
        np.testing.assert_allclose(Ac.toarray(), G[np.ix_(con, con)], rtol=0,
                                   atol=1e-5 * np.abs(d).max())  # float32 stencils
        assert (Ac != Ac.T).nnz == 0
        A = Ac


def test_a_small_grid_is_solved_exactly_on_one_level():
    """Up to COARSEST points the hierarchy is one level, factored: a cycle is A^-1 b; singular
    (free boundary, lambda 0), a solution of A x = b for a consistent b."""
    rng = np.random.default_rng(3)
    mask = rng.random((20, 25)) < 0.8
    mask[8:12, 10:15] = True
    for boundary, lam in (("zero", 0.0), ("free", 0.4), ("free", 0.0)):
        mg, act, diag = _hierarchy(mask, lam, boundary)
        assert len(mg.levels) == 1
        on = act > 0
        A = system_matrix(on[1:-1, 1:-1], lam, boundary)
        b = np.where(on, rng.normal(size=act.shape), 0.0)
        if lam == 0 and boundary == "free":
            import scipy.ndimage as ndi

            lab, k = ndi.label(on)
            for c in range(1, k + 1):
                b[lab == c] -= b[lab == c].mean()  # consistent: every component sums to 0
        x = mg.cycle(b, np.zeros(act.shape))
        assert np.all(x[~on] == 0)
        np.testing.assert_allclose(A @ x[on], b[on], rtol=0, atol=1e-9)
        if boundary == "zero":
            np.testing.assert_allclose(x[on], sla.spsolve(A.tocsc(), b[on]), atol=1e-9)


def test_the_factor_of_a_semi_definite_matrix_drops_the_null_pivots():
    rng = np.random.default_rng(4)
    B = rng.normal(size=(7, 7))
    spd = B @ B.T + 0.5 * np.eye(7)
    L = _cholesky_psd(spd)
    np.testing.assert_allclose(L, np.linalg.cholesky(spd), atol=1e-12)
    path = np.diag([1.0, 2, 2, 1]) - np.eye(4, k=1) - np.eye(4, k=-1)  # a Laplacian: singular
    two = np.zeros((8, 8))
    two[:4, :4] = two[4:, 4:] = path
    L = _cholesky_psd(two)
    assert np.count_nonzero(np.diag(L)) == 6 and L[3, 3] == 0 and L[7, 7] == 0
    assert not L[:, 3].any() and not L[:, 7].any()
    keep = [0, 1, 2, 4, 5, 6]
    np.testing.assert_allclose((L @ L.T)[np.ix_(keep, keep)], two[np.ix_(keep, keep)],
                               atol=1e-12)


def _arrays(obj, seen):
    """Every numpy array an object refers to (attributes, slots, lists, tuples), once."""
    if isinstance(obj, np.ndarray):
        seen.setdefault(id(obj), obj)
        return
    if isinstance(obj, (list, tuple)):
        for o in obj:
            _arrays(o, seen)
        return
    names = list(getattr(obj, "__dict__", {})) + list(getattr(type(obj), "__slots__", ()))
    for name in names:
        if hasattr(obj, name):
            _arrays(getattr(obj, name), seen)


def test_the_hierarchy_counts_every_array_it_holds():
    """The kept hierarchy's memory, as the budget of the kept ones counts it, is that of every
    array it holds (the deflation's too), each once."""
    from nodes.solve import poisson, screened_poisson

    yy, xx = np.mgrid[0:70, 0:64]
    mask = (xx - 32) ** 2 + (yy - 35) ** 2 < 30 ** 2
    g = np.random.default_rng(5).normal(size=(70, 64, 2))
    for boundary, lam in (("zero", 0.0), ("free", 0.3)):
        poisson._HIERARCHIES.clear()
        screened_poisson(g, mask, None, lam, boundary)
        key = (poisson.digest(mask), boundary, lam * lam)
        pre, recorded = poisson._HIERARCHIES._items[key]
        mg = pre.mg if lam > 0 else pre
        assert len(mg.work) == 4 and len(mg.levels) >= 3
        seen = {}
        _arrays(pre, seen)
        assert recorded == sum(a.nbytes for a in seen.values())
        assert mg.nbytes() == recorded - (pre.lab.nbytes + pre.r1.nbytes + pre.coef.nbytes
                                          if lam > 0 else 0)
    poisson._HIERARCHIES.clear()


THIN = {"wide": (3, 230), "tall": (230, 3), "both": (41, 37)}


@pytest.mark.parametrize("shape", sorted(THIN))
def test_restriction_and_interpolation_are_transposes_written_from_their_definition(shape):
    """The restriction is P^T and the coarse correction P, with P the bilinear interpolation
    (also along one axis only, on grids too thin to coarsen along the other); and the coarse
    operators of such grids are P^T A P too."""
    from nodes.solve.multigrid import _prolong_bands, _restrict_bands

    H, W = THIN[shape]
    rng = np.random.default_rng(6)
    mask = rng.random((H, W)) < 0.85
    mg, act, diag = _hierarchy(mask, 0.2, "zero")
    assert len(mg.levels) >= 2
    lev, nxt = mg.levels[0], mg.levels[1]
    assert (lev.cy, lev.cx) == {"wide": (False, True), "tall": (True, False),
                                "both": (True, True)}[shape]
    on, con = act > 0, nxt.act > 0
    P = _interpolation(on, nxt.act.shape, lev.cy, lev.cx)
    r = np.where(on, rng.normal(size=act.shape), 0.0)
    bc = np.full(nxt.act.shape, 7.0)
    _restrict_bands(nxt.act, r, bc, lev.cy, lev.cx, nxt.rows)
    want = (P.T @ r[on]).reshape(nxt.act.shape)
    np.testing.assert_allclose(bc[con], want[con], rtol=0, atol=1e-12)
    assert np.all(bc[1:-1, 1:-1][~con[1:-1, 1:-1]] == 0)
    xc = np.where(con, rng.normal(size=con.shape), 0.0)
    x = np.where(on, 1.5, 0.0)
    _prolong_bands(act, xc, x, lev.cy, lev.cx, lev.rows)
    np.testing.assert_allclose(x[on], 1.5 + P @ xc.ravel(), rtol=0, atol=1e-12)
    assert np.all(x[~on] == 0)
    A = system_matrix(on[1:-1, 1:-1], 0.2, "zero")
    G = (P.T @ A @ P).toarray()
    d = np.diag(G)
    assert np.array_equal(con.ravel(), d > 1e-12)
    np.testing.assert_allclose(level_matrix(nxt).toarray(), G[np.ix_(con.ravel(), con.ravel())],
                               rtol=0, atol=1e-5 * d.max())
