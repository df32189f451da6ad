"""height_to_gradient and rescale_height: plain-loop references, and the round trip through
solve on an analytic bump and on a real scan's height."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from nodes.classic.fields import height_gradient, rescale
from nodes.solve import screened_poisson


def _ref_gradient(z, fg):
    """Loops: the mean of the two edge differences per axis, z = 0 off the foreground."""
    H, W = z.shape

    def at(i, j):
        return z[i, j] if 0 <= i < H and 0 <= j < W and fg[i, j] else 0.0

    g = np.zeros((H, W, 2))
    for i in range(H):
        for j in range(W):
            if not fg[i, j]:
                continue
            g[i, j, 0] = ((at(i, j + 1) - at(i, j)) + (at(i, j) - at(i, j - 1))) / 2
            g[i, j, 1] = ((at(i - 1, j) - at(i, j)) + (at(i, j) - at(i + 1, j))) / 2
    return g


def _rmse_pct(a, b, fg):
    return 100 * np.sqrt(np.mean((a - b)[fg] ** 2)) / np.ptp(b[fg])


def test_gradient_matches_loops():
    rng = np.random.default_rng(1)
    z = rng.normal(size=(9, 11)) * 5
    fg = rng.random((9, 11)) > 0.3
    got = height_gradient(z, fg)
    assert got.dtype == np.float32 and got.shape == (9, 11, 2)
    np.testing.assert_allclose(got, _ref_gradient(z, fg), atol=1e-5)
    np.testing.assert_allclose(height_gradient(z), _ref_gradient(z, np.ones_like(fg)), atol=1e-5)


def test_gradient_axes_follow_the_spec():
    # z grows to the right and toward row 0 (y up): both components positive
    yy, xx = np.mgrid[0:20, 0:20].astype(float)
    z = 2.0 * xx + 3.0 * (19 - yy)
    g = height_gradient(z)
    np.testing.assert_allclose(g[5:15, 5:15, 0], 2.0)
    np.testing.assert_allclose(g[5:15, 5:15, 1], 3.0)


def test_round_trip_analytic_bump():
    H, W = 96, 112
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    z = 30 * np.exp(-((xx - 55) ** 2 + (yy - 47) ** 2) / (2 * 11.0 ** 2))
    back = screened_poisson(height_gradient(z), None, None, 0.0, "zero")
    assert _rmse_pct(back, z, np.ones((H, W), bool)) < 1.0
    # on a mask: a raised cosine bump that vanishes at the silhouette
    r = np.hypot(xx - 55, yy - 47)
    fg = r < 40
    zb = np.where(fg, 25 * np.cos(np.pi * r / 80) ** 2, 0.0)
    back = screened_poisson(height_gradient(zb, fg), fg, None, 0.0, "zero")
    assert _rmse_pct(back, zb, fg) < 1.0


def _harmonic_from_border(z, fg):
    """The harmonic function (5-point Laplacian, spsolve) equal to z on the foreground's border
    pixels: what a scan's height would be without any relief of its own."""
    from scipy import ndimage

    border = fg & ~ndimage.binary_erosion(fg)
    inner = fg & ~border
    idx = -np.ones(z.shape, int)
    idx[inner] = np.arange(inner.sum())
    rows, cols, vals, rhs = [], [], [], np.zeros(inner.sum())
    for i, j in zip(*np.nonzero(inner)):
        p = idx[i, j]
        rows.append(p), cols.append(p), vals.append(4.0)
        for di, dj in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            q = (i + di, j + dj)
            if inner[q]:
                rows.append(p), cols.append(idx[q]), vals.append(-1.0)
            else:
                rhs[p] += z[q]
    A = sp.csr_matrix((vals, (rows, cols)), shape=(inner.sum(),) * 2)
    out = np.where(border, z, 0.0)
    out[inner] = sla.spsolve(A.tocsc(), rhs)
    return out


def test_round_trip_real_elevation_model(shared_data):
    """A measured height field (USGS elevation model): its relief over the surface spanned by
    its border comes back within 1% RMSE."""
    z = np.load(shared_data / "depth" / "jacksboro_fault_dem.npz")["elevation"].astype(float)
    z = (z - z.min()) * 0.2  # metres to about a pixel's spacing
    fg = np.ones(z.shape, bool)
    relief = z - _harmonic_from_border(z, fg)
    back = screened_poisson(height_gradient(relief, fg), fg, None, 0.0, "zero")
    assert _rmse_pct(back, relief, fg) < 1.0


def test_round_trip_rendered_scan(shared_data):
    """A rendered scan (the Stanford bunny): steep slopes at its silhouette and self-occlusion
    steps are spread over neighbouring pixels by the round trip, so only a rough match holds
    (measured about 18% RMSE of the range; README, Choices)."""
    from nodes.mesh_io import load_mesh
    from nodes.render_mesh import render_mesh

    v, f = load_mesh(shared_data / "meshes" / "stanford-bunny.obj")
    r = render_mesh(v, f, size=160, up="z")
    z, fg = np.asarray(r.height, np.float64), np.asarray(r.mask)
    back = screened_poisson(height_gradient(z, fg), fg, None, 0.0, "zero")
    assert _rmse_pct(back, z, fg) < 25.0
    assert np.corrcoef(back[fg], z[fg])[0, 1] > 0.95


def _ref_rescale(z, fg, depth):
    lo = min(z[i, j] for i, j in zip(*np.nonzero(fg)))
    hi = max(z[i, j] for i, j in zip(*np.nonzero(fg)))
    out = np.zeros_like(z)
    for i, j in zip(*np.nonzero(fg)):
        out[i, j] = depth * (z[i, j] - lo) / (hi - lo)
    return out


@pytest.mark.parametrize("depth", [1.0, 7.5, 300.0])
def test_rescale_matches_loops(depth):
    rng = np.random.default_rng(2)
    z = rng.normal(size=(8, 10)) * 4 + 10
    fg = rng.random((8, 10)) > 0.4
    got = rescale(z, fg, depth)
    np.testing.assert_allclose(got, _ref_rescale(z, fg, depth), rtol=1e-5, atol=1e-4)
    assert got[fg].min() == 0 and got[fg].max() == pytest.approx(depth)
    assert not got[~fg].any()


def test_rescale_of_a_flat_height_is_zero():
    assert not rescale(np.full((4, 5), 3.0), None, 10.0).any()


def _ref_inner(z, fg):
    """Loops: per axis, the mean of the differences to the foreground neighbours (one-sided
    at a silhouette, 0 with none); y up, so the row difference changes sign."""
    H, W = z.shape
    gx, gy = np.zeros((H, W)), np.zeros((H, W))
    for i in range(H):
        for j in range(W):
            if not fg[i, j]:
                continue
            dx = [z[i, j + 1] - z[i, j]] if j + 1 < W and fg[i, j + 1] else []
            dx += [z[i, j] - z[i, j - 1]] if j > 0 and fg[i, j - 1] else []
            dy = [z[i + 1, j] - z[i, j]] if i + 1 < H and fg[i + 1, j] else []
            dy += [z[i, j] - z[i - 1, j]] if i > 0 and fg[i - 1, j] else []
            gx[i, j] = np.mean(dx) if dx else 0.0
            gy[i, j] = -np.mean(dy) if dy else 0.0
    return gx, gy


def test_inner_slopes_match_loops_at_silhouettes_and_isolated_pixels():
    from nodes.classic.fields import inner_slopes

    rng = np.random.default_rng(9)
    z = rng.random((11, 13)) * 10
    fg = rng.random((11, 13)) < 0.7
    gx, gy = inner_slopes(z, fg)
    rx, ry = _ref_inner(z, fg)
    np.testing.assert_allclose(gx, rx, atol=1e-12)
    np.testing.assert_allclose(gy, ry, atol=1e-12)
    ramp = np.add.outer(np.zeros(6), 2.0 * np.arange(7))  # dz/dx = 2 everywhere
    gx, gy = inner_slopes(ramp, np.ones((6, 7), bool))
    assert np.allclose(gx, 2.0) and np.allclose(gy, 0.0)


def test_a_gradient_with_non_finite_values_on_the_foreground_is_refused():
    from graph.errors import InputDataError
    from nodes.classic.fields import check_gradient

    g = np.zeros((5, 6, 2))
    g[0, 0, 1] = np.inf
    mask = np.ones((5, 6), bool)
    with pytest.raises(InputDataError) as e:
        check_gradient(g, mask)
    assert e.value.field == "gradient"
    mask[0, 0] = False  # off the foreground it does not matter
    assert check_gradient(g, mask).sum() == 29


def test_a_blur_of_no_width_only_masks():
    from nodes.classic.fields import masked_blur

    rng = np.random.default_rng(4)
    fg = rng.random((6, 7)) > 0.4
    v2 = rng.normal(size=(6, 7)).astype(np.float32)
    v3 = rng.normal(size=(6, 7, 2))
    for sigma in (0.0, -1.0):
        got2, got3 = masked_blur(v2, fg, sigma), masked_blur(v3, fg, sigma)
        assert got2.dtype == np.float32 and got3.dtype == np.float64
        np.testing.assert_array_equal(got2, np.where(fg, v2, 0))
        np.testing.assert_array_equal(got3, np.where(fg[..., None], v3, 0))
    ints = masked_blur(np.arange(42).reshape(6, 7), fg, 0.0)
    assert ints.dtype == np.float64


def test_the_height_nodes_and_what_they_refuse():
    from graph.errors import InputDataError
    from nodes.classic.fields import (gradient_parts, height_to_gradient_node,
                                      rescale_height_node)

    rng = np.random.default_rng(6)
    z = (rng.random((7, 9)) * 10).astype(np.float32)
    fg = rng.random((7, 9)) > 0.3
    np.testing.assert_array_equal(height_to_gradient_node.spec.call(height=z, mask=fg),
                                  height_gradient(z, fg))
    np.testing.assert_array_equal(height_to_gradient_node.spec.call(height=z),
                                  height_gradient(z))
    np.testing.assert_array_equal(rescale_height_node.spec.call(height=z, mask=fg, depth=3.0),
                                  rescale(z, fg, 3.0))
    assert rescale_height_node.spec.call(height=z).max() == pytest.approx(20.0)  # the default
    for node in (height_to_gradient_node, rescale_height_node):
        with pytest.raises(InputDataError) as e:
            node.spec.call(height=z, mask=np.zeros((7, 9), bool))
        assert e.value.field == "mask" and "no foreground" in str(e.value)
        bad = np.where(fg, z, np.nan)
        node.spec.call(height=bad, mask=fg)  # the background is not read
        bad[fg.nonzero()[0][0], fg.nonzero()[1][0]] = np.inf
        with pytest.raises(InputDataError) as e:
            node.spec.call(height=bad, mask=fg)
        assert e.value.field == "height" and "non-finite" in str(e.value)
    g32, fg32, mag = gradient_parts(np.ones((3, 4, 2), np.float32) * np.float32([3, 4]), None)
    assert g32.dtype == np.float32 and fg32.all() and np.allclose(mag, 5.0)
    g64, _, _ = gradient_parts(np.ones((3, 4, 2), np.int32), None)
    assert g64.dtype == np.float64
