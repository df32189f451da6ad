"""unsharp_gradient (Kerber 2007): loop reference; more fine detail than linear compression
at the same depth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nodes.classic.cignoni import compress
from nodes.classic.fields import height_gradient, masked_blur, rescale
from nodes.classic.kerber import unsharp, unsharp_gradient_node
from nodes.solve import screened_poisson
from tests.nodes.classic._ref import (assert_bounds_are_the_records,
                                      assert_defaults_are_the_nodes, ref_blur)


@pytest.mark.parametrize("threshold,sigma,boost", [(2.0, 1.0, 3.0), (100.0, 1.5, 0.5)])
def test_matches_loops(threshold, sigma, boost):
    rng = np.random.default_rng(7)
    g = rng.normal(size=(11, 12, 2)) * 1.5
    fg = rng.random((11, 12)) > 0.2
    kept = np.zeros_like(g)
    for i in range(11):
        for j in range(12):
            if fg[i, j] and math.hypot(*g[i, j]) <= threshold:
                kept[i, j] = g[i, j]
    coarse = ref_blur(kept, fg, sigma)
    ref = np.where(fg[..., None], coarse + boost * (kept - coarse), 0.0)
    np.testing.assert_allclose(unsharp(g, fg, threshold, sigma, boost), ref, atol=1e-5)


def test_boost_one_only_removes_outliers():
    g = np.zeros((6, 7, 2))
    g[..., 0] = 0.5
    g[3, 3] = (30.0, 0.0)
    out = unsharp(g, None, 5.0, 2.0, 1.0)
    assert out[3, 3, 0] == 0 and np.allclose(np.delete(out[..., 0].ravel(), 3 * 7 + 3), 0.5)


def _fine_energy(z, fg):
    inner = fg & (masked_blur(fg.astype(float), fg, 3.0) > 0.999)
    return float(np.std((z - masked_blur(z, fg, 2.0))[inner]))


def test_more_fine_detail_than_linear_compression_at_the_same_depth():
    H, W = 96, 96
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    r = np.hypot(xx - 48, yy - 48)
    fg = r < 42
    z = np.where(fg, 60 * np.sqrt(np.clip(1 - (r / 44) ** 2, 0, 1)) + 0.8 * np.sin(xx / 1.3)
                 * np.sin(yy / 1.7), 0.0)
    depth = 8.0
    linear = rescale(compress(z, fg, 0.1, "linear"), fg, depth)
    g = unsharp(height_gradient(z, fg), fg, threshold=5.0, sigma=4.0, boost=3.0)
    kerber = rescale(screened_poisson(g, fg, None, 0.0, "zero"), fg, depth)
    assert np.ptp(kerber[fg]) == pytest.approx(np.ptp(linear[fg]))
    assert _fine_energy(kerber, fg) > 1.2 * _fine_energy(linear, fg)


def test_the_function_defaults_are_the_nodes():
    assert_defaults_are_the_nodes(unsharp, unsharp_gradient_node,
                                  {"threshold": "threshold", "sigma": "sigma", "boost": "boost"})


def test_a_slope_at_the_threshold_is_kept():
    """Only slopes above the threshold are outliers: (3, 4) has |g| = 5, kept at threshold 5."""
    g = np.zeros((5, 5, 2))
    g[2, 2] = (3.0, 4.0)
    g[0, 0] = (3.0, 4.0001)
    out = unsharp(g, None, threshold=5.0, sigma=1.0, boost=1.0)
    np.testing.assert_allclose(out[2, 2], (3.0, 4.0))
    assert not out[0, 0].any()


def test_the_params_are_bounded_as_recorded():
    assert_bounds_are_the_records(unsharp_gradient_node)


def test_the_node_unsharpens_its_foreground_and_refuses_non_finite_slopes():
    from graph.errors import InputDataError

    rng = np.random.default_rng(8)
    g = rng.normal(size=(7, 8, 2)).astype(np.float32) * 3
    fg = rng.random((7, 8)) > 0.3
    got = unsharp_gradient_node.spec.call(gradient=g, mask=fg, sigma=1.5, boost=2.0)
    np.testing.assert_array_equal(got, unsharp(g, fg, 5.0, 1.5, 2.0))
    np.testing.assert_array_equal(unsharp_gradient_node.spec.call(gradient=g), unsharp(g))
    bad = g.copy()
    bad[fg.nonzero()[0][0], fg.nonzero()[1][0], 1] = np.inf
    with pytest.raises(InputDataError) as e:
        unsharp_gradient_node.spec.call(gradient=bad, mask=fg)
    assert e.value.field == "gradient"
