"""gradient: g = -(nx, ny) * nz^alpha, equation (lap), with the signs of docs/conventions.md."""

from __future__ import annotations

import numpy as np
import pytest

from graph.errors import ParamError
from nodes.gradient import gradient_node, normals_to_gradient


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_alpha_minus_one_inverts_height_to_normals():
    rng = np.random.default_rng(0)
    zx, zy = rng.normal(size=(2, 20, 30)) * 3
    n = unit(np.stack([-zx, -zy, np.ones_like(zx)], -1)).astype(np.float32)
    g = normals_to_gradient(n, alpha=-1)
    np.testing.assert_allclose(g[..., 0], zx, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(g[..., 1], zy, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("alpha", [0.0, 1.0, 2.0, 2.5, -0.5, -1.0])
def test_formula(alpha):
    rng = np.random.default_rng(1)
    n = unit(rng.normal(size=(10, 12, 3)) + [0, 0, 2.5])
    n[..., 2] = np.abs(n[..., 2]) + 0.05
    n = unit(n).astype(np.float32)
    g = normals_to_gradient(n, alpha)
    expect = -n[..., :2].astype(float) * (n[..., 2:].astype(float) ** alpha)
    np.testing.assert_allclose(g, expect, rtol=1e-5, atol=1e-6)
    assert g.dtype == np.float32 and g.shape == (10, 12, 2)


def test_background_and_backfacing_stay_finite():
    n = np.zeros((4, 5, 3), np.float32)
    n[1, 1] = [1, 0, 0]               # nz = 0: a silhouette
    n[1, 2] = unit(np.array([0.6, 0.0, -0.8]))  # facing away
    n[2, 2] = [np.nan, 0, 1]          # broken value
    for alpha in (-1.0, 0.0, 1.0, 3.0):
        g = normals_to_gradient(n, alpha)
        assert np.all(np.isfinite(g))
        assert np.all(g[0] == 0) and np.all(g[2, 2] == 0)  # background, non-finite -> (0, 0)
    g = normals_to_gradient(n, -1.0)
    assert g[1, 1, 0] == pytest.approx(-1000.0)  # clamped to nz_min = 1e-3: steep, finite
    assert g[1, 2, 0] < -100
    # alpha >= 0 only attenuates: never larger than |(nx, ny)|
    g = normals_to_gradient(n, 1.0)
    assert np.all(np.abs(g) <= 1.0)


def test_larger_alpha_gives_smaller_gradients():
    n = unit(np.array([[[0.5, 0.3, 0.4], [0.1, 0.0, 0.99]]])).astype(np.float32)
    mags = [np.linalg.norm(normals_to_gradient(n, a), axis=-1) for a in (-1, 0, 1, 2)]
    for a, b in zip(mags, mags[1:]):
        assert np.all(a > b)


def test_node_declaration():
    spec = gradient_node.spec
    assert spec.param("alpha").default == 1.0
    spec.param("alpha").check(-1.0)
    with pytest.raises(ParamError):
        spec.param("alpha").check(-1.5)
    n = np.zeros((3, 3, 3), np.float32)
    n[..., 2] = 1
    assert np.all(gradient_node.spec.call(normals=n, alpha=1.0) == 0)


def test_declared_defaults_and_bounds_at_their_edges():
    """Through the declaration, as a recipe runs it: alpha = 1 (the paper's default) and
    nz_min = 1e-3 when nothing is set; alpha >= -1 and 0 < nz_min <= 1."""
    from tests.nodes._run import run_node

    n = unit(np.array([[[0.6, 0.0, 0.8], [1.0, 0.0, 0.0]]])).astype(np.float32)
    g = run_node("gradient", {"normals": n})["gradient"]
    np.testing.assert_allclose(g[0, 0], [-0.6 * 0.8, 0.0], rtol=1e-6)  # alpha 1: -nx nz
    np.testing.assert_allclose(g[0, 1], [-1e-3, 0.0], rtol=1e-6)  # nz 0 clamped to 1e-3
    g = run_node("gradient", {"normals": n}, alpha=-1, nz_min=1)["gradient"]
    np.testing.assert_allclose(g[0], [[-0.6, 0.0], [-1.0, 0.0]], rtol=1e-6)  # nz >= 1: -n_xy
    spec = gradient_node.spec
    # the function's own default is the declaration's
    np.testing.assert_array_equal(normals_to_gradient(n), normals_to_gradient(n, 1.0))
    for name, ok, bad in (("alpha", [-1.0, 50.0, 100.0], [-1.0 - 1e-9, 100.0 + 1e-9]),
                          ("nz_min", [1.0, 1e-9], [0.0, 1.0 + 1e-9, -1e-3])):
        for v in ok:
            assert spec.param(name).check(v) == v
        for v in bad:
            with pytest.raises(ParamError):
                spec.param(name).check(v)


def _formula(normals, alpha, nz_min=1e-3):
    """The numpy formula the kernel evaluates (float32 throughout)."""
    n = np.asarray(normals, dtype=np.float32)
    nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
    with np.errstate(over="ignore"):  # the huge components: their squares are inf, still > 0
        ok = np.isfinite(n).all(axis=-1) & ((nx * nx + ny * ny + nz * nz) > 0)
    nzc = np.maximum(np.where(ok, nz, 1.0), np.float32(nz_min))
    s = np.power(nzc, np.float32(alpha)) if alpha not in (0, 1, -1) else \
        {0: np.ones_like(nzc), 1: nzc, -1: 1.0 / nzc}[alpha]
    return np.stack([np.where(ok, -nx * s, 0.0), np.where(ok, -ny * s, 0.0)], -1)


@pytest.mark.parametrize("alpha", [0.0, 1.0, -1.0, 0.7, 2.5, -0.5, 40.0])
def test_kernel_is_the_numpy_formula(alpha):
    """Within float32 rounding of the power (exactly for alpha 0, 1, -1), on awkward input:
    back-facing, grazing, zero, tiny (squares underflow in float32), huge and non-finite."""
    rng = np.random.default_rng(7)
    n = rng.normal(size=(33, 41, 3)).astype(np.float32)
    n[rng.random((33, 41)) < 0.2] = 0
    flat = n.reshape(-1, 3)
    flat[:7] = [(1, 0, 0), (0, 0, -1), (1e-30, 0, 0), (3e38, 3e38, 1), (np.nan, 0, 1),
                (0, np.inf, 1), (0, 0, 1e-5)]
    for arg in (n, n.astype(np.float64), n[::-1, ::2]):
        got = normals_to_gradient(arg, alpha)
        assert got.dtype == np.float32
        w = _formula(arg, alpha)
        if alpha in (0.0, 1.0, -1.0):
            assert np.array_equal(got, w)
        else:
            np.testing.assert_allclose(got, w, rtol=3e-7, atol=0)


def test_alpha_minus_one_is_the_division_bit_for_bit():
    """For alpha = -1 the scale is 1 / nz, the float32 division (docs: identical results for
    alpha 0, 1 and -1), not a power: the C library's powf(nz, -1) differs from it in the last
    bit for a few nz in a thousand. A dense sweep of nz over [nz_min, 1] meets such values."""
    nz = np.linspace(1e-3, 1.0, 20000).astype(np.float32).reshape(100, 200)
    nx = np.sqrt(np.float32(1.0) - nz * nz)
    ny = np.float32(0.5) * nx
    n = np.stack([nx, ny, nz], -1)
    g = normals_to_gradient(n, -1.0)
    s = np.float32(1.0) / nz
    assert np.array_equal(g[..., 0], -nx * s) and np.array_equal(g[..., 1], -ny * s)
    # alpha 1 and 0: the product and the components themselves
    assert np.array_equal(normals_to_gradient(n, 1.0)[..., 0], -nx * nz)
    assert np.array_equal(normals_to_gradient(n, 0.0)[..., 1], -ny)


def test_every_vector_of_nonzero_length_is_foreground():
    """Only the zero vector (and non-finite ones) is background: vectors whose components'
    squares would cancel under any other sign still get -(nx, ny) max(nz, nz_min)^alpha."""
    rows = np.array([[0.6, 0.6, 0.0], [0.6, 0.0, 0.6], [0.0, 0.6, 0.6], [0.5, 0.5, 0.70710677],
                     [0.0, 0.0, 0.25], [-0.6, 0.6, 0.0]], np.float32)
    n = rows[None]
    for alpha in (-1.0, 0.0, 1.0, 2.0):
        g = normals_to_gradient(n, alpha)
        s = np.maximum(rows[:, 2], np.float32(1e-3)).astype(np.float64) ** alpha
        np.testing.assert_allclose(g[0], -rows[:, :2] * s[:, None], rtol=1e-6)
        assert np.all(np.abs(g[0, :4]).sum(axis=-1) > 0)


def test_only_an_image_of_three_components_is_taken():
    for shape in ((4, 5), (4, 5, 2), (4, 5, 4), (4, 5, 3, 1)):
        with pytest.raises(ValueError) as e:
            normals_to_gradient(np.zeros(shape, np.float32))
        assert str(e.value) == f"normals must be (H, W, 3), got shape {shape}"
