"""Assembly of the screened Poisson system against the energy itself: A = D^T D and
b = D^T t for the energy's rows (one per counted edge, one per pixel for the h term), the count
of non-finite inputs, and the padding of the grid for the multigrid."""

from __future__ import annotations

import numpy as np
import pytest

from nodes.solve import NonFinite, screened_poisson, system_matrix, system_rhs
from nodes.solve.assembly import assemble_padded


def energy_rows(g, mask, h, lam, boundary):
    """The energy's least-squares rows ``D z ~ t``: for each counted edge z_q - z_p against the
    edge's gradient sample (the mean of its two pixels', or the foreground pixel's alone toward
    the background with ``zero``), and lambda (z_p - h_p) for each foreground pixel."""
    H, W = mask.shape
    idx = -np.ones((H, W), int)
    idx[mask] = np.arange(mask.sum())
    n = int(mask.sum())
    D, t = [], []

    def fg(i, j):
        return 0 <= i < H and 0 <= j < W and mask[i, j]

    # every edge between a pixel and its neighbour to the right (+x) or above (+y)
    for i in range(-1, H + 1):
        for j in range(-1, W + 1):
            for qi, qj, c in ((i, j + 1, 0), (i - 1, j, 1)):
                a, b = fg(i, j), fg(qi, qj)
                row = np.zeros(n)
                if a and b:
                    row[idx[qi, qj]], row[idx[i, j]] = 1.0, -1.0
                    e = 0.5 * (g[i, j, c] + g[qi, qj, c])
                elif boundary == "zero" and a:
                    row[idx[i, j]] = -1.0  # z_q = 0 beyond
                    e = g[i, j, c]
                elif boundary == "zero" and b:
                    row[idx[qi, qj]] = 1.0  # z_p = 0 below or to the left
                    e = g[qi, qj, c]
                else:
                    continue
                D.append(row)
                t.append(e)
    if lam > 0:
        for i, j in zip(*np.nonzero(mask)):
            row = np.zeros(n)
            row[idx[i, j]] = lam
            D.append(row)
            t.append(lam * (0.0 if h is None else h[i, j]))
    return np.array(D).reshape(-1, n), np.array(t)


def _mask(H, W, seed):
    rng = np.random.default_rng(seed)
    mask = rng.random((H, W)) < 0.65
    mask[0, :3] = mask[-1, -3:] = mask[2:5, 0] = mask[-4:, -1] = True
    mask[H // 2, :] = False
    mask[H // 2, W // 2] = True  # often isolated
    return mask


@pytest.mark.parametrize("boundary", ["zero", "free"])
@pytest.mark.parametrize("lam,with_h", [(0.0, False), (0.7, False), (0.7, True)])
def test_matrix_and_right_hand_side_are_those_of_the_energy(boundary, lam, with_h):
    H, W = 9, 12
    mask = _mask(H, W, 21)
    rng = np.random.default_rng(22)
    g = rng.normal(size=(H, W, 2))
    h = rng.normal(size=(H, W)) * 3 if with_h else None
    D, t = energy_rows(g, mask, h, lam, boundary)
    A_ref, b_ref = D.T @ D, D.T @ t
    A = system_matrix(mask, lam, boundary).toarray()
    np.testing.assert_allclose(A, A_ref, rtol=0, atol=1e-12)
    b, diag, fg = system_rhs(g, mask, h, lam, boundary)
    assert b.shape == diag.shape == fg.shape == (H, W) and b.dtype == diag.dtype == np.float64
    assert np.array_equal(fg, mask)
    np.testing.assert_allclose(b[mask], b_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(diag[mask], np.diag(A_ref), rtol=0, atol=1e-12)
    assert np.all(b[~mask] == 0) and np.all(diag[~mask] == 0)


def test_the_whole_picture_and_other_dtypes():
    """No mask = every pixel; an integer or float32 gradient (and h) gives the float64 system."""
    rng = np.random.default_rng(23)
    gi = rng.integers(-3, 4, size=(6, 7, 2))
    hi = rng.integers(-5, 5, size=(6, 7))
    full = np.ones((6, 7), bool)
    D, t = energy_rows(gi.astype(float), full, hi.astype(float), 0.5, "zero")
    for g, h in ((gi, hi), (gi.astype(np.float32), hi.astype(np.float32)),
                 (gi.astype(np.float32), hi), (gi, hi.astype(np.float32))):
        b, diag, fg = system_rhs(g, None, h, 0.5, "zero")
        assert fg.all()
        np.testing.assert_allclose(b.ravel(), D.T @ t, rtol=0, atol=1e-6)
        np.testing.assert_allclose(diag.ravel(), np.diag(D.T @ D), rtol=0, atol=1e-12)


def test_non_finite_inputs_are_counted_on_the_foreground_only():
    """Each foreground pixel with a non-finite gradient counts once, and each other one with a
    non-finite h (lambda > 0); the background and, at lambda 0, h are not read; the solve
    refuses with the field (the gradient first) and its count."""
    rng = np.random.default_rng(24)
    H, W = 10, 11
    mask = rng.random((H, W)) < 0.6
    g = rng.normal(size=(H, W, 2))
    h = rng.normal(size=(H, W))
    g[rng.random((H, W, 2)) < 0.15] = np.nan
    g[0, 0] = (np.inf, -np.inf)
    h[rng.random((H, W)) < 0.2] = -np.inf
    mask[0, 0] = True
    bad_g = ~np.isfinite(g).all(axis=-1)
    n_g = int((mask & bad_g).sum())
    n_h = int((mask & ~bad_g & ~np.isfinite(h)).sum())
    assert n_g > 0 and n_h > 0 and int((mask & bad_g & ~np.isfinite(h)).sum()) > 0
    assert assemble_padded(g, mask, h, 0.5, "zero")[3] == (n_g, n_h)
    assert assemble_padded(g, mask, h, 0.0, "free")[3] == (n_g, 0)
    assert assemble_padded(g, ~mask & ~bad_g, h, 0.0, "zero")[3] == (0, 0)
    with pytest.raises(NonFinite, match=f"^{n_g} foreground pixels have a non-finite gradient$") as e:
        screened_poisson(g, mask, h, 0.5, "zero")
    assert (e.value.field, e.value.count) == ("gradient", n_g) and isinstance(e.value, ValueError)
    good = np.where(bad_g[..., None], 0.0, g)
    all_h = int((mask & ~np.isfinite(h)).sum())
    with pytest.raises(NonFinite, match=f"^{all_h} foreground pixels have a non-finite h$") as e:
        screened_poisson(good, mask, h, 0.5, "free")
    assert (e.value.field, e.value.count) == ("h", all_h) and all_h > n_h


@pytest.mark.parametrize("H,W", [(1, 1), (3, 4), (4, 3), (8, 9), (10, 17), (33, 2)])
def test_the_grid_is_padded_to_odd_sizes_with_inactive_pixels(H, W):
    """The assembled grids have a ghost frame, and an interior of odd size along every axis of
    more than 3 pixels (the multigrid coarsens those), the extra row or column inactive."""
    mask = np.ones((H, W), bool)
    act, diag, b, bad = assemble_padded(np.ones((H, W, 2)), mask, None, 0.0, "zero")
    assert bad == (0, 0) and act.shape == diag.shape == b.shape
    n, m = act.shape[0] - 2, act.shape[1] - 2
    for size, got in ((H, n), (W, m)):
        assert got == (size + 1 if size > 3 and size % 2 == 0 else size)
    assert np.array_equal(act[1:H + 1, 1:W + 1] > 0, mask)
    assert act.sum() == H * W and not b[act == 0].any()


def test_h_is_read_in_the_gradients_precision():
    """h of any dtype enters as the gradient's dtype (one compiled assembly a dtype): with a
    float32 gradient, a float64 h gives exactly the system of its float32 rounding."""
    rng = np.random.default_rng(25)
    g = rng.normal(size=(7, 8, 2)).astype(np.float32)
    h = rng.normal(size=(7, 8)) * 100
    mask = rng.random((7, 8)) < 0.7
    b64, d64, _ = system_rhs(g, mask, h, 0.9, "free")
    b32, d32, _ = system_rhs(g, mask, h.astype(np.float32), 0.9, "free")
    assert np.array_equal(b64, b32) and np.array_equal(d64, d32)
    g64 = g.astype(np.float64)
    b, _, _ = system_rhs(g64, mask, h.astype(np.float32), 0.9, "free")
    bx, _, _ = system_rhs(g64, mask, h.astype(np.float32).astype(np.float64), 0.9, "free")
    assert np.array_equal(b, bx)
    assert not np.array_equal(b, system_rhs(g64, mask, h, 0.9, "free")[0])  # not rounded


def test_the_system_matrix_screens_nothing_unless_asked():
    mask = np.ones((5, 6), bool)
    mask[2, 1:4] = False
    plain = system_matrix(mask)  # lambda 0 by default: L alone
    assert abs(plain - system_matrix(mask, 0.0)).max() == 0
    assert abs(system_matrix(mask, 0.5) - plain).max() == pytest.approx(0.25)
