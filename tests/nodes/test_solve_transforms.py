"""The exact solvers of a whole-picture foreground against a sparse direct solve of the
assembled matrix: the sine transform with tridiagonal solves (zero boundary) and the cosine
transform (free boundary), and the tridiagonal solve against scipy's banded solver."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse.linalg as sla

from nodes.solve import screened_poisson, system_matrix
from nodes.solve.transforms import _tridiagonal_columns, solve_dct, solve_dst

SIZES = [(1, 1), (1, 6), (5, 1), (2, 2), (7, 10), (12, 9)]


@pytest.mark.parametrize("H,W", SIZES)
@pytest.mark.parametrize("lam", [0.0, 0.8])
def test_sine_transform_solve_is_the_zero_boundary_system(H, W, lam):
    b = np.random.default_rng(H * 100 + W).normal(size=(H, W))
    A = system_matrix(np.ones((H, W), bool), lam, "zero").tocsc()
    want = sla.spsolve(A, b.ravel()).reshape(H, W) if H * W > 1 else b / A[0, 0]
    np.testing.assert_allclose(solve_dst(b.copy(), lam * lam), want, rtol=0,
                               atol=1e-10 * np.abs(want).max())


@pytest.mark.parametrize("H,W", SIZES)
def test_cosine_transform_solve_is_the_free_boundary_system(H, W):
    b = np.random.default_rng(H * 100 + W + 1).normal(size=(H, W))
    lam = 0.6
    A = system_matrix(np.ones((H, W), bool), lam, "free").tocsc()
    want = sla.spsolve(A, b.ravel()).reshape(H, W) if H * W > 1 else b / A[0, 0]
    np.testing.assert_allclose(solve_dct(b.copy(), lam * lam), want, rtol=0,
                               atol=1e-10 * np.abs(want).max())


@pytest.mark.parametrize("H,W", [(2, 2), (7, 10), (12, 9)])
def test_cosine_transform_at_lambda_zero_gives_the_zero_mean_solution(H, W):
    """lambda 0, free: L z = b - mean(b) (the consistent part), z of zero mean."""
    b = np.random.default_rng(H + W).normal(size=(H, W)) + 3.0
    z = solve_dct(b.copy(), 0.0)
    L = system_matrix(np.ones((H, W), bool), 0.0, "free")
    assert abs(z.mean()) < 1e-12
    np.testing.assert_allclose(L @ z.ravel(), (b - b.mean()).ravel(), rtol=0, atol=1e-10)


def test_tridiagonal_columns_against_a_banded_solver():
    rng = np.random.default_rng(31)
    for H in (1, 2, 9):
        y = rng.normal(size=(H, 5))
        d = 2.0 + rng.random(5) * 3
        want = np.stack([scipy.linalg.solve_banded((1, 1), np.vstack(
            [np.r_[0, -np.ones(H - 1)], np.full(H, d[k]), np.r_[-np.ones(H - 1), 0]]), y[:, k])
            for k in range(5)], axis=1)
        got = _tridiagonal_columns(y.copy(), d)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_a_quadratic_height_integrates_back_exactly():
    """z = a x^2 + c y^2 + e x y has a constant Laplacian; its exact gradient samples give the
    free-boundary solve z back up to a constant, on the transform path and the multigrid path:
    the midpoint rule is exact for a quadratic."""
    H, W = 14, 17
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    x, y = xx, -yy  # y up
    z = 0.3 * x ** 2 - 0.2 * y ** 2 + 0.15 * x * y
    g = np.stack([0.6 * x + 0.15 * y, -0.4 * y + 0.15 * x], -1)
    mask = np.ones((H, W), bool)
    mask[5, 0] = False  # a mask that is not whole: multigrid
    for m, method in ((None, "transform"), (mask, "multigrid")):
        info = {}
        out = screened_poisson(g, m, None, 0.0, "free", tol=1e-12, info=info)
        assert info["method"] == method
        sel = np.ones((H, W), bool) if m is None else m
        np.testing.assert_allclose(out[sel], (z - z[sel].mean())[sel], rtol=0, atol=1e-8)


def test_the_transform_needs_the_whole_picture():
    mask = np.ones((6, 7), bool)
    mask[2, 3] = False
    with pytest.raises(ValueError, match="the transform solver needs the whole image"):
        screened_poisson(np.zeros((6, 7, 2)), mask, None, 0.0, "zero", method="transform")
    info = {}
    screened_poisson(np.ones((6, 7, 2)), None, None, 0.0, "zero", info=info)
    assert info["method"] == "transform" and info["iterations"] == 0
    assert info["residual"] < 1e-12
