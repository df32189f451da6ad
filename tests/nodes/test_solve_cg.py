"""The conjugate gradients of the solve and what they report: the residual in ``info`` against
the assembled sparse matrix, the stop at the first iteration within ``tol``, the iteration
limit, the deflated preconditioner against its formula, the vector steps against numpy, and the
convergence rate the V-cycle preconditioner gives."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage as ndi

from graph.context import Context
from nodes.solve import component_mean_zero, screened_poisson, solve_node, system_matrix, system_rhs
from nodes.solve.assembly import assemble_padded
from nodes.solve.cg import (Deflated, _apply0s, _cg_direction_s, _cg_update_s, _dot_s, pcg,
                            residual_norms)
from nodes.solve.multigrid import Multigrid


def _border_mask(H, W, seed, density=0.8):
    """A speckled mask that holds pixels on all four borders of the picture."""
    rng = np.random.default_rng(seed)
    mask = rng.random((H, W)) < density
    mask[0, ::3] = mask[-1, 1::3] = mask[::2, 0] = mask[1::2, -1] = True
    return mask


def _true_residual(z, g, mask, h, lam, boundary):
    A = system_matrix(mask, lam, boundary)
    b, _, fg = system_rhs(g, mask, h, lam, boundary)
    return np.linalg.norm(b[fg] - A @ z[fg]) / np.linalg.norm(b[fg])


class _Count:
    def __init__(self):
        self.n = 0

    def update(self, n=1):
        self.n += n


CASES = [("zero", 0.0), ("zero", 0.3), ("free", 0.3), ("free", 0.0)]


@pytest.mark.parametrize("boundary,lam", CASES)
def test_the_reported_residual_is_that_of_the_returned_height(boundary, lam):
    """info["residual"] = |b - A z| / |b| of the z returned, over every foreground pixel
    (the first and last rows and columns too), also when the solve stops early."""
    H, W = 30, 33  # an even height: the assembled grid is padded by an inactive row
    mask = _border_mask(H, W, 1)
    rng = np.random.default_rng(2)
    g = rng.normal(size=(H, W, 2))
    h = rng.normal(size=(H, W)) * 4
    for maxiter in (1, 2):
        info = {}
        z = screened_poisson(g, mask, h, lam, boundary, maxiter=maxiter, info=info)
        assert info["method"] == "multigrid" and info["iterations"] == maxiter
        want = _true_residual(z, g, mask, h, lam, boundary)
        assert want > 1e-6  # not converged yet: the number means something
        assert info["residual"] == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("scale", [1e-3, 1e3])
@pytest.mark.parametrize("boundary,lam", [("zero", 0.0), ("free", 0.3)])
def test_it_stops_at_the_first_iteration_within_tol(scale, boundary, lam):
    """The relative residual decides the stop, whatever the size of the right-hand side: the
    solve stops at the first iteration whose residual is within tol; one iteration fewer is
    not; the progress is told once per iteration."""
    H, W = 28, 31
    mask = _border_mask(H, W, 3, 0.75)
    g = np.random.default_rng(4).normal(size=(H, W, 2)) * scale
    for tol in (1e-4, 1e-8):
        info, bar = {}, _Count()
        z = screened_poisson(g, mask, None, lam, boundary, tol=tol, progress=bar, info=info)
        k = info["iterations"]
        assert bar.n == k >= 2
        assert _true_residual(z, g, mask, None, lam, boundary) <= 1.01 * tol
        assert info["residual"] <= 1.01 * tol
        short = {}
        z1 = screened_poisson(g, mask, None, lam, boundary, tol=tol, maxiter=k - 1, info=short)
        assert short["iterations"] == k - 1
        assert _true_residual(z1, g, mask, None, lam, boundary) > tol
        assert short["residual"] > tol


def test_the_iteration_limit_and_the_node_warning():
    """maxiter bounds the iterations; the node warns when the residual stays above
    max(10 tol, 1e-5), saying after how many iterations, and not when the solve converged; its
    progress counts up to the iterations made, out of maxiter."""
    mask = _border_mask(26, 27, 5)
    g = np.random.default_rng(6).normal(size=(26, 27, 2))
    info = {}
    screened_poisson(g, mask, None, 0.0, "zero", tol=1e-300, maxiter=4, info=info)
    assert info["iterations"] == 4
    seen = []
    ctx = Context(quiet=True, on_progress=lambda node, done, total: seen.append((done, total)))
    z = solve_node.spec.call(gradient=g.astype(np.float32), mask=mask, maxiter=2, ctx=ctx)
    assert z.dtype == np.float32 and np.all(z[~mask] == 0)
    assert seen == [(1, 2), (2, 2)]
    assert len(ctx.warnings) == 1 and "stopped after 2 iterations" in ctx.warnings[0]
    ctx = Context(quiet=True)
    solve_node.spec.call(gradient=g.astype(np.float32), mask=mask, ctx=ctx)
    assert ctx.warnings == []


def test_a_zero_right_hand_side_gives_zero_without_iterating():
    mask = _border_mask(20, 21, 7)
    for boundary, lam in CASES:
        info = {}
        z = screened_poisson(np.zeros((20, 21, 2)), mask, None, lam, boundary, info=info)
        assert np.all(z == 0) and info["iterations"] == 0 and info["residual"] == 0.0


def _deflation_case():
    """A free-boundary system with lambda > 0 on a mask of several components (a large one, small
    ones, single pixels), grid large enough for a multigrid of several levels."""
    yy, xx = np.mgrid[0:41, 0:38]
    mask = (xx - 18) ** 2 + (yy - 20) ** 2 < 15 ** 2
    mask[1:4, 1:5] = True
    mask[38:40, 30:37] = True
    mask[1, 36] = mask[39, 2] = mask[20, 36] = True
    lam = 0.2
    act, diag, _, _ = assemble_padded(np.zeros((41, 38, 2)), mask, None, lam, "free")
    mg = Multigrid(act, diag, d0=4.0 + lam * lam)
    assert len(mg.levels) >= 2
    return act, diag, mg, lam


def test_the_deflated_preconditioner_is_its_formula():
    """B r = Q r + (I - Q A) V (I - A Q) r with Q = Z (Z^T A Z)^-1 Z^T, Z the indicators of the
    4-connected components, V the V-cycle: computed with the sparse matrix and compared; and B
    A x = x for x constant on each component."""
    act, diag, mg, lam = _deflation_case()
    lam2 = lam * lam
    on = act > 0
    pre = Deflated(mg, act, diag, lam2)
    A = system_matrix(on[1:-1, 1:-1], lam, "free")
    lab, k = ndi.label(on)
    assert k == 6
    labv = lab[on]
    Z = np.zeros((len(labv), k))
    Z[np.arange(len(labv)), labv - 1] = 1.0
    ZAZ = Z.T @ (A @ Z)
    np.testing.assert_allclose(ZAZ, np.diag(lam2 * Z.sum(0)), atol=1e-12)

    def Q(v):
        return Z @ np.linalg.solve(ZAZ, Z.T @ v)

    def V(v):
        grid = np.zeros(act.shape)
        grid[on] = v
        return mg.cycle(grid, np.zeros(act.shape))[on]

    rng = np.random.default_rng(8)
    for _ in range(2):
        r = rng.normal(size=on.sum())
        v = V(r - A @ Q(r))
        want = Q(r) + v - Q(A @ v)
        grid = np.zeros(act.shape)
        grid[on] = r
        got = pre.cycle(grid, np.zeros(act.shape))
        np.testing.assert_allclose(got[on], want, rtol=0, atol=1e-10 * np.abs(want).max())
        assert np.all(got[~on] == 0)
    c = rng.normal(size=k + 1)
    grid = np.zeros(act.shape)
    grid[on] = A @ c[labv]
    got = pre.cycle(grid, np.zeros(act.shape))
    np.testing.assert_allclose(got[on], c[labv], rtol=0, atol=1e-10)


def test_residual_norms_against_the_matrix():
    """|b - A x|^2 and |b|^2 over the active pixels, border rows and columns included."""
    mask = _border_mask(19, 23, 9)
    for boundary, lam in CASES:
        act, diag, _, _ = assemble_padded(np.zeros((19, 23, 2)), mask, None, lam, boundary)
        on = act > 0
        A = system_matrix(on[1:-1, 1:-1], lam, boundary)
        rng = np.random.default_rng(10)
        x, b = (np.where(on, rng.normal(size=act.shape), 0.0) for _ in range(2))
        rr, bb = residual_norms(act, diag, x, b)
        assert rr == pytest.approx(np.sum((b[on] - A @ x[on]) ** 2), rel=1e-12)
        assert bb == pytest.approx(np.sum(b[on] ** 2), rel=1e-12)


def test_the_vector_steps_against_numpy():
    """The conjugate gradients' steps over the active segments in their pieces: y = A x (and x .
    y), dot products, x += alpha p with r -= alpha A p (and |r|^2), p = z + beta p; nothing is
    written off the active pixels."""
    mask = _border_mask(37, 35, 11, 0.7)
    act, diag, _, _ = assemble_padded(np.zeros((37, 35, 2)), mask, None, 0.1, "zero")
    mg = Multigrid(act, diag, d0=4.01)
    segs, chunks = mg.segs, mg.chunks
    assert len(chunks) == 9 and chunks[-1] == len(segs)
    on = act > 0
    A = system_matrix(on[1:-1, 1:-1], 0.1, "zero")
    rng = np.random.default_rng(12)
    x, p, z, r, Ap = (np.where(on, rng.normal(size=act.shape), 0.0) for _ in range(5))
    y = np.zeros(act.shape)
    s = _apply0s(segs, chunks, diag, x, y)
    np.testing.assert_allclose(y[on], A @ x[on], rtol=0, atol=1e-12)
    assert np.all(y[~on] == 0)
    assert s == pytest.approx(x[on] @ (A @ x[on]), rel=1e-12)
    assert _dot_s(segs, chunks, x, p) == pytest.approx(x[on] @ p[on], rel=1e-12)
    x1, r1 = x.copy(), r.copy()
    rr = _cg_update_s(segs, chunks, x1, r1, p, Ap, 0.37)
    np.testing.assert_allclose(x1, x + 0.37 * p, rtol=0, atol=1e-14)
    np.testing.assert_allclose(r1, r - 0.37 * Ap, rtol=0, atol=1e-14)
    assert rr == pytest.approx(np.sum((r - 0.37 * Ap) ** 2), rel=1e-12)
    p1 = p.copy()
    _cg_direction_s(segs, chunks, p1, z, -1.7)
    np.testing.assert_allclose(p1, z - 1.7 * p, rtol=0, atol=1e-14)


def test_pcg_without_a_preconditioner_is_conjugate_gradients():
    """With the identity as preconditioner, pcg is textbook conjugate gradients: its iterates
    and residual history match a plain numpy version step for step."""
    mask = _border_mask(17, 16, 13)
    act, diag, b, _ = assemble_padded(np.random.default_rng(14).normal(size=(17, 16, 2)), mask,
                                      None, 0.5, "zero")
    mg = Multigrid(act, diag, d0=4.25)
    on = act > 0
    A = system_matrix(on[1:-1, 1:-1], 0.5, "zero")

    class Identity:
        def cycle(self, r, z):
            z[...] = r
            return z

    x, hist = pcg(mg.segs, mg.chunks, diag, b, Identity(), 1e-300, 6)
    bv = b[on]
    xr, rv = np.zeros_like(bv), bv.copy()
    pv, rz = rv.copy(), rv @ rv
    want = []
    for _ in range(6):
        Apv = A @ pv
        alpha = rz / (pv @ Apv)
        xr += alpha * pv
        rv -= alpha * Apv
        want.append(np.linalg.norm(rv) / np.linalg.norm(bv))
        rz_new = rv @ rv
        pv = rv + rz_new / rz * pv
        rz = rz_new
    np.testing.assert_allclose(hist, want, rtol=1e-9)
    np.testing.assert_allclose(x[on], xr, rtol=0, atol=1e-10 * np.abs(xr).max())
    assert np.all(x[~on] == 0)


def test_component_mean_zero():
    rng = np.random.default_rng(15)
    fg = np.zeros((12, 14), bool)
    fg[1:5, 1:6] = fg[7:11, 3:13] = fg[0, 13] = True
    z = rng.normal(size=fg.shape) + 5.0
    before = z.copy()
    out = component_mean_zero(z, fg)
    assert out is z
    lab, k = ndi.label(fg)
    for c in range(1, k + 1):
        sel = lab == c
        np.testing.assert_allclose(z[sel], before[sel] - before[sel].mean(), atol=1e-12)
    assert np.array_equal(z[~fg], before[~fg])
    none = before.copy()
    assert component_mean_zero(none, np.zeros(fg.shape, bool)) is none
    assert np.array_equal(none, before)


MASKS = {
    "disc with a hole": lambda yy, xx: (((xx - 40) ** 2 + (yy - 36) ** 2 < 33 ** 2)
                                        & ~((xx - 48) ** 2 + (yy - 30) ** 2 < 10 ** 2)),
    "speckle": lambda yy, xx: np.random.default_rng(16).random(xx.shape) < 0.7,
    "strips": lambda yy, xx: (xx % 9 < 6) | (yy % 23 == 0),
}


RATE_CASES = ([("disc with a hole", b, lam) for b, lam in CASES]
              + [(shape, "zero", lam) for shape in ("speckle", "strips") for lam in (0.0, 0.3)]
              + [("strips", "free", 0.3)])


@pytest.mark.parametrize("shape,boundary,lam", RATE_CASES)
def test_the_v_cycle_makes_conjugate_gradients_converge_in_a_few_iterations(shape, boundary, lam):
    """The preconditioner is a good one: a relative residual of 1e-8 in at most 9 iterations
    on any of these masks (plain conjugate gradients needs hundreds here)."""
    yy, xx = np.mgrid[0:72, 0:81]
    mask = MASKS[shape](yy, xx)
    g = np.random.default_rng(17).normal(size=(72, 81, 2))
    h = np.random.default_rng(18).normal(size=(72, 81))
    info = {}
    screened_poisson(g, mask, h, lam, boundary, tol=1e-8, info=info)
    assert info["levels"] >= 3
    assert info["residual"] <= 1e-8 and info["iterations"] <= 9, info


def test_the_node_warns_exactly_when_the_residual_exceeds_ten_times_tol():
    """The warning threshold is max(10 tol, 1e-5): a stop just above 10 tol warns, just below
    does not; far below tol but under 1e-5 does not either."""
    mask = _border_mask(24, 25, 19)
    g = np.random.default_rng(20).normal(size=(24, 25, 2)).astype(np.float32)
    info = {}
    screened_poisson(g, mask, None, 0.0, "zero", tol=1e-300, maxiter=2, info=info)
    r = info["residual"]
    assert r > 1e-4
    for tol, warned in ((r / 10 * (1 - 1e-6), True), (r / 10 * (1 + 1e-6), False)):
        ctx = Context(quiet=True)
        solve_node.spec.call(gradient=g, mask=mask, tol=tol, maxiter=2, ctx=ctx)
        assert len(ctx.warnings) == warned, (tol, r)
    for maxiter in range(3, 12):
        info = {}
        screened_poisson(g, mask, None, 0.0, "zero", tol=1e-300, maxiter=maxiter, info=info)
        if info["residual"] < 1e-5:
            break
    assert 1e-7 < info["residual"] < 1e-5
    ctx = Context(quiet=True)
    solve_node.spec.call(gradient=g, mask=mask, tol=1e-300, maxiter=maxiter, ctx=ctx)
    assert ctx.warnings == []
