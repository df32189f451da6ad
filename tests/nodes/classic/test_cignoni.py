"""compress_depth (Cignoni et al. 1997): loop reference, monotone in depth, the range kept."""

from __future__ import annotations

import numpy as np
import pytest

from nodes.classic.cignoni import compress, compress_depth_node
from tests.nodes.classic._ref import assert_bounds_are_the_records, assert_defaults_are_the_nodes


def _ref(z, fg, ratio, mode):
    pts = list(zip(*np.nonzero(fg)))
    lo = min(z[p] for p in pts)
    hi = max(z[p] for p in pts)
    r = hi - lo
    out = np.zeros_like(z)
    for p in pts:
        if mode == "linear":
            out[p] = ratio * (z[p] - lo)
        else:
            dist = hi - z[p]  # behind the nearest point
            big = ratio * r / (1 - ratio)
            out[p] = ratio * r - big * dist / (big + dist)
    return out


@pytest.mark.parametrize("mode", ["linear", "perspective"])
@pytest.mark.parametrize("ratio", [0.05, 0.3, 0.9])
def test_matches_loops(mode, ratio):
    rng = np.random.default_rng(3)
    z = rng.random((7, 9)) * 50
    fg = rng.random((7, 9)) > 0.3
    got = compress(z, fg, ratio, mode)
    np.testing.assert_allclose(got, _ref(z, fg, ratio, mode), rtol=1e-5, atol=1e-4)
    assert not got[~fg].any()
    assert got[fg].min() == pytest.approx(0, abs=1e-5)
    assert got[fg].max() == pytest.approx(ratio * np.ptp(z[fg]), rel=1e-5)


@pytest.mark.parametrize("mode", ["linear", "perspective"])
def test_monotone_in_depth(mode):
    rng = np.random.default_rng(4)
    z = rng.random(2000) * 300
    out = compress(z.reshape(40, 50), None, 0.08, mode).ravel().astype(np.float64)
    order = np.argsort(z)
    assert (np.diff(out[order]) >= -1e-6).all()
    if mode == "perspective":  # strictly: distinct depths stay distinct
        assert (np.diff(out[order]) > 0).sum() >= len(z) - 2


def test_perspective_keeps_near_forms_and_flattens_far_ones():
    z = np.linspace(0, 100, 101)[None, :]  # 100 = nearest
    lin = compress(z, None, 0.2, "linear")[0]
    per = compress(z, None, 0.2, "perspective")[0]
    near = np.diff(per[-10:]).mean() / np.diff(lin[-10:]).mean()
    far = np.diff(per[:10]).mean() / np.diff(lin[:10]).mean()
    assert near > 3 and far < 0.5


def test_ratio_one_is_identity_up_to_offset():
    z = np.arange(12.0).reshape(3, 4) + 5
    np.testing.assert_allclose(compress(z, None, 1.0, "perspective"), z - 5)


def test_the_node_compresses_its_foreground_and_refuses_what_is_not_finite():
    from graph.context import null_context
    from graph.errors import InputDataError
    from nodes.classic.cignoni import compress_depth_node

    rng = np.random.default_rng(5)
    z = rng.random((12, 15)).astype(np.float32) * 40
    fg = np.ones_like(z, bool)
    fg[:, :3] = False
    got = compress_depth_node(z, fg, "linear", 0.25, null_context())
    np.testing.assert_allclose(got, np.where(fg, _ref(z.astype(np.float64), fg, 0.25,
                                                      "linear"), 0), rtol=1e-5, atol=1e-5)
    assert got.dtype == np.float32 and (got[~fg] == 0).all()
    bad = z.copy()
    bad[5, 7] = np.nan
    with pytest.raises(InputDataError):
        compress_depth_node(bad, fg, "linear", 0.25, null_context())


def test_the_function_defaults_are_the_nodes():
    assert_defaults_are_the_nodes(compress, compress_depth_node, {"ratio": "ratio", "mode": "mode"})


@pytest.mark.parametrize("mode", ["linear", "perspective"])
def test_a_flat_foreground_becomes_zero_and_a_shallow_one_is_compressed(mode):
    """No range: all zero (and finite, also in perspective, where D would be 0); a range below
    one pixel is compressed like any other."""
    fg = np.ones((4, 5), bool)
    fg[0] = False
    flat = np.where(fg, 3.0, 9.0)
    out = compress(flat, fg, 0.3, mode)
    assert out.dtype == np.float32 and np.all(out == 0)
    z = np.linspace(0.0, 0.5, 20).reshape(4, 5)
    got = compress(z, None, 0.3, mode)
    np.testing.assert_allclose(got, _ref(z, np.ones((4, 5), bool), 0.3, mode), atol=1e-7)
    assert got.max() == pytest.approx(0.15)


def test_the_params_are_bounded_as_recorded():
    assert_bounds_are_the_records(compress_depth_node)
