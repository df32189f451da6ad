"""attenuate_gradient (Weyrich et al. 2007): loop reference of the single-scale formula and of
the band weighting; the height steps at occluding contours stay below tau."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nodes.classic.fields import height_gradient
from nodes.classic.weyrich import attenuate, attenuate_gradient_node
from nodes.solve import screened_poisson
from tests.nodes.classic._ref import (assert_bounds_are_the_records,
                                      assert_defaults_are_the_nodes, ref_blur)


def _ref_single(g, fg, a, tau):
    out = np.zeros_like(g)
    for i in range(g.shape[0]):
        for j in range(g.shape[1]):
            m = math.hypot(g[i, j, 0], g[i, j, 1])
            if fg[i, j] and 0 < m <= tau:
                out[i, j] = g[i, j] / m * math.log(1 + a * m) / a
    return out


@pytest.mark.parametrize("a,tau", [(4.0, 5.0), (0.5, 1.0), (20.0, 100.0)])
def test_single_scale_matches_loops(a, tau):
    rng = np.random.default_rng(5)
    g = rng.normal(size=(8, 9, 2)) * 3
    fg = rng.random((8, 9)) > 0.25
    got = attenuate(g, fg, a, tau)
    np.testing.assert_allclose(got, _ref_single(g, fg, a, tau), rtol=1e-5, atol=1e-6)
    # the magnitude never grows, the direction is kept
    m0, m1 = np.hypot(*np.moveaxis(g, -1, 0)), np.hypot(*np.moveaxis(got, -1, 0))
    assert (m1 <= m0 + 1e-6).all()
    keep = m1 > 0
    cos = (g[keep] * got[keep]).sum(-1) / (m0[keep] * m1[keep])
    np.testing.assert_allclose(cos, 1.0, atol=1e-5)


def test_bands_match_loops():
    rng = np.random.default_rng(6)
    g = rng.normal(size=(12, 13, 2))
    fg = np.ones((12, 13), bool)
    fg[:3, :4] = False
    weights = [2.0, 0.5]
    got = attenuate(g, fg, 2.0, 10.0, weights)
    single = _ref_single(g, fg, 2.0, 10.0)
    b1 = ref_blur(single, fg, 1.0)
    b2 = ref_blur(single, fg, 2.0)
    ref = weights[0] * (single - b1) + weights[1] * (b1 - b2) + b2
    ref[~fg] = 0
    np.testing.assert_allclose(got, ref, atol=1e-5)
    # unit weights give the single-scale result back
    np.testing.assert_allclose(attenuate(g, fg, 2.0, 10.0, [1, 1, 1]), single, atol=1e-5)


def test_steps_at_occluding_contours_are_bounded_by_tau():
    H, W = 64, 80
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    z = 0.2 * xx + 5.0 * np.sin(yy / 9.0)  # a gentle ramp ...
    z[16:48, 20:60] += 60.0  # ... with a box standing 60 px proud of it
    fg = np.ones((H, W), bool)
    tau = 3.0
    g = attenuate(height_gradient(z, fg), fg, a=2.0, threshold=tau)
    zr = screened_poisson(g, fg, None, 0.0, "zero")
    steps = np.concatenate([np.abs(np.diff(zr, axis=0)).ravel(),
                            np.abs(np.diff(zr, axis=1)).ravel()])
    assert np.abs(np.diff(z, axis=1)).max() > 50  # the input jumps far more than tau
    assert steps.max() <= tau


def test_the_function_defaults_are_the_nodes():
    assert_defaults_are_the_nodes(attenuate, attenuate_gradient_node,
                                  {"a": "a", "threshold": "threshold", "bands": "bands"})


def test_a_slope_at_tau_is_kept_and_the_background_is_zero_whatever_it_holds():
    g = np.zeros((5, 6, 2))
    g[2, 2] = (3.0, 4.0)
    g[0, 0] = (3.0, 4.0001)
    fg = np.ones((5, 6), bool)
    fg[:, 5] = False
    g[:, 5] = np.nan  # the background is not read
    for bands in ((), (1.0, 2.0)):
        out = attenuate(g, fg, a=2.0, threshold=5.0, bands=bands)
        assert np.all(out[:, 5] == 0) and np.all(np.isfinite(out))
        if not bands:
            np.testing.assert_allclose(out[2, 2], np.array([0.6, 0.8]) * np.log1p(10.0) / 2.0,
                                       rtol=1e-6)
            assert not out[0, 0].any()
            assert not out[3:].any()  # zero slopes stay zero


def test_the_params_are_bounded_as_recorded():
    assert_bounds_are_the_records(attenuate_gradient_node)


def test_the_node_attenuates_its_foreground_and_refuses_non_finite_slopes():
    from graph.errors import InputDataError

    rng = np.random.default_rng(8)
    g = rng.normal(size=(7, 8, 2)).astype(np.float32) * 3
    fg = rng.random((7, 8)) > 0.3
    got = attenuate_gradient_node.spec.call(gradient=g, mask=fg, a=2.0, bands=[1.0, 1.5])
    np.testing.assert_array_equal(got, attenuate(g, fg, 2.0, 5.0, [1.0, 1.5]))
    np.testing.assert_array_equal(attenuate_gradient_node.spec.call(gradient=g), attenuate(g))
    bad = g.copy()
    bad[fg.nonzero()[0][0], fg.nonzero()[1][0], 0] = np.nan
    with pytest.raises(InputDataError) as e:
        attenuate_gradient_node.spec.call(gradient=bad, mask=fg)
    assert e.value.field == "gradient"
