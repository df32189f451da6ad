"""depth_normal_relief (Ji et al. 2014): against a loop-and-spsolve reference of both schemes;
lambda ties the result to the base."""

from __future__ import annotations

import numpy as np
import pytest

from nodes.classic.ji2014 import depth_normal, depth_normal_relief_node
from tests.helpers import sphere_normals
from tests.nodes.classic._ref import (assert_bounds_are_the_records,
                                      assert_defaults_are_the_nodes, ref_blur, ref_screened)


def _inputs():
    n, fg = sphere_normals(18, 20)
    yy, xx = np.mgrid[0:18, 0:20].astype(float)
    z = np.where(fg, n[..., 2] * 8 + 0.3 * np.sin(xx), 0.0)
    return z, n.astype(np.float64), fg


def _ref(z, n, fg, lam, scheme, ratio, sigma, nz_min):
    lo = z[fg].min()
    base = ratio * ref_blur(np.where(fg, z - lo, 0.0), fg, sigma)
    gn = np.zeros(z.shape + (2,))
    for i, j in zip(*np.nonzero(fg)):
        nz = max(n[i, j, 2], nz_min)
        gn[i, j] = (-n[i, j, 0] / nz, -n[i, j, 1] / nz)
    detail = gn - ref_blur(gn, fg, sigma)
    if scheme == "I":
        return np.where(fg, base + ref_screened(detail, fg, None, 0.0, "free"), 0.0)
    H, W = z.shape
    gb = np.zeros_like(gn)

    def at(i, j):
        return base[i, j] if 0 <= i < H and 0 <= j < W and fg[i, j] else 0.0

    for i, j in zip(*np.nonzero(fg)):
        gb[i, j] = ((at(i, j + 1) - at(i, j - 1)) / 2, (at(i - 1, j) - at(i + 1, j)) / 2)
    return ref_screened(gb + detail, fg, base, lam, "zero")


@pytest.mark.parametrize("scheme,lam", [("II", 1.0), ("II", 0.0), ("I", 1.0)])
def test_matches_reference(scheme, lam):
    z, n, fg = _inputs()
    got = depth_normal(z, n, fg, lam, scheme, 0.2, 1.5, 0.2)
    np.testing.assert_allclose(got, _ref(z, n, fg, lam, scheme, 0.2, 1.5, 0.2), atol=2e-3)
    assert not got[~fg].any()


def test_lambda_ties_the_relief_to_the_base():
    z, n, fg = _inputs()
    base = 0.2 * ref_blur(np.where(fg, z - z[fg].min(), 0.0), fg, 1.5)
    far = [np.abs(depth_normal(z, n, fg, lam, "II", 0.2, 1.5, 0.2) - base)[fg].mean()
           for lam in (0.1, 1.0, 10.0)]
    assert far[0] > far[1] > far[2]


def test_the_function_defaults_are_the_nodes_and_the_papers():
    """lambda 1 and scheme II: the setting the seed paper quotes for its comparison."""
    assert_defaults_are_the_nodes(depth_normal, depth_normal_relief_node,
                                  {"lam": "lambda", "scheme": "scheme", "ratio": "ratio",
                                   "sigma": "sigma", "nz_min": "nz_min"})
    spec = depth_normal_relief_node.spec
    assert spec.param("lambda").default == 1.0 and spec.param("scheme").default == "II"


def test_the_params_are_bounded_as_recorded():
    assert_bounds_are_the_records(depth_normal_relief_node)


def test_the_foreground_is_the_mask_where_the_normals_are_not_zero():
    """Pixels outside the mask, or with zero normals, are left out: the relief is that of the
    inputs restricted to the rest, 0 elsewhere."""
    z, n, fg = _inputs()
    mask = fg.copy()
    mask[:, :6] = False  # the mask cuts the normals' support
    holed = n.copy()
    holed[8:11, 9:13] = 0.0  # zero normals inside the mask
    inner = mask & (np.abs(holed).sum(-1) > 0)
    for scheme in ("I", "II"):
        got = depth_normal(z, holed, mask, 1.0, scheme, 0.2, 1.5, 0.2)
        want = depth_normal(np.where(inner, z, 0.0), np.where(inner[..., None], holed, 0.0),
                            inner, 1.0, scheme, 0.2, 1.5, 0.2)
        np.testing.assert_array_equal(got, want)
        assert not got[~inner].any() and got[inner].any()
    assert not depth_normal(z, np.zeros_like(n), fg).any()


def test_the_node_refuses_non_finite_normals_on_the_foreground_only():
    from graph.errors import InputDataError

    z, n, fg = _inputs()
    got = depth_normal_relief_node.spec.call(height=z, normals=n, mask=fg, sigma=1.5)
    np.testing.assert_array_equal(got, depth_normal(z, n, fg, 1.0, "II", 0.1, 1.5, 0.2))
    bad = n.copy()
    bad[~fg] = np.nan
    depth_normal_relief_node.spec.call(height=z, normals=bad, mask=fg)
    bad[fg.nonzero()[0][0], fg.nonzero()[1][0], 2] = np.inf
    with pytest.raises(InputDataError) as e:
        depth_normal_relief_node.spec.call(height=z, normals=bad, mask=fg)
    assert e.value.field == "normals" and "non-finite" in str(e.value)
