"""Lambert preview: light direction convention, brightness of planes, exaggeration."""

from __future__ import annotations

import numpy as np
import pytest

from nodes.shade import lambert_shade, light_direction, shade_node


def _plane(p, q, h=20, w=24):
    """z = p x + q y with x = column, y = -row (docs/conventions.md: y up)."""
    rows, cols = np.mgrid[0:h, 0:w]
    return (p * cols + q * (-rows)).astype(np.float32)


def _expected(p, q, az, el):
    lx = np.cos(np.deg2rad(el)) * np.sin(np.deg2rad(az))
    ly = np.cos(np.deg2rad(el)) * np.cos(np.deg2rad(az))
    lz = np.sin(np.deg2rad(el))
    return max(0.0, (-p * lx - q * ly + lz) / np.sqrt(p * p + q * q + 1))


def test_light_direction_convention():
    np.testing.assert_allclose(light_direction(0, 0), [0, 1, 0], atol=1e-12)    # from the top
    np.testing.assert_allclose(light_direction(90, 0), [1, 0, 0], atol=1e-12)   # from the right
    np.testing.assert_allclose(light_direction(0, 90), [0, 0, 1], atol=1e-12)   # overhead
    l = light_direction(315, 45)
    assert l[0] < 0 and l[1] > 0 and l[2] > 0  # default: top-left
    assert np.linalg.norm(l) == pytest.approx(1.0)


@pytest.mark.parametrize("p,q", [(0.3, -0.2), (-0.5, 0.4), (0.0, 1.0), (2.0, 0.0)])
def test_planes_match_the_lambert_formula(p, q):
    img = lambert_shade(_plane(p, q), 315, 45)
    assert img.dtype == np.float32 and img.shape == (20, 24)
    np.testing.assert_allclose(img, _expected(p, q, 315, 45), atol=1e-5)


def test_plane_facing_the_light_is_brighter_than_one_facing_away():
    # light from the top-left: a plane rising toward the bottom-right faces it (normal tilts
    # toward -x, +y)
    toward = lambert_shade(_plane(0.5, -0.5)).mean()
    flat = lambert_shade(_plane(0.0, 0.0)).mean()
    away = lambert_shade(_plane(-0.5, 0.5)).mean()
    assert toward > flat > away
    assert flat == pytest.approx(np.sin(np.deg2rad(45)), abs=1e-6)
    # turning the light round swaps them
    assert lambert_shade(_plane(0.5, -0.5), azimuth=135).mean() < flat


def test_dome_is_lit_on_the_light_side():
    rows, cols = np.mgrid[0:64, 0:64]
    z = np.sqrt(np.clip(30.0 ** 2 - (cols - 32) ** 2 - (rows - 32) ** 2, 0, None))
    img = lambert_shade(z.astype(np.float32))
    assert img[20, 20] > img[44, 44]   # top-left brighter than bottom-right
    img_r = lambert_shade(z.astype(np.float32), azimuth=90)
    assert img_r[32, 44] > img_r[32, 20]  # light from +x: right side brighter


def test_exaggeration():
    z = _plane(0.2, -0.2)
    base = lambert_shade(z)
    twice = lambert_shade(z, exaggeration=2.0)
    # exaggerating by e is shading the e-times steeper plane
    np.testing.assert_allclose(twice, lambert_shade(_plane(0.4, -0.4)), atol=1e-6)
    assert twice.mean() > base.mean()  # facing the light: tilting further toward it
    away = _plane(-0.2, 0.2)
    assert lambert_shade(away, exaggeration=3.0).mean() < lambert_shade(away).mean()
    np.testing.assert_allclose(lambert_shade(z, exaggeration=0.0), np.sin(np.deg2rad(45)),
                               atol=1e-6)


def test_output_range_and_non_finite_input():
    z = np.random.default_rng(0).normal(size=(16, 16)).astype(np.float32) * 50
    z[3, 3] = np.nan
    img = lambert_shade(z)
    assert np.all(np.isfinite(img)) and img.min() >= 0 and img.max() <= 1


def test_node_declaration():
    spec = shade_node.spec
    assert spec.type == "shade"
    assert {p.name: p.default for p in spec.params} == {
        "azimuth": 315.0, "elevation": 45.0, "exaggeration": 1.0}
    out = shade_node.spec.call(height=_plane(0.1, 0.1), azimuth=315.0, elevation=45.0, exaggeration=1.0)
    assert out.shape == (20, 24)


def _formula(height, azimuth, elevation, exaggeration):
    """The numpy formula the kernel evaluates (float64, NaN as 0, numpy.gradient slopes)."""
    z = np.nan_to_num(np.asarray(height, dtype=np.float64))
    with np.errstate(all="ignore"):
        gx = np.gradient(z, axis=1) if z.shape[1] > 1 else np.zeros_like(z)
        gy = -np.gradient(z, axis=0) if z.shape[0] > 1 else np.zeros_like(z)
    with np.errstate(all="ignore"):
        gx *= exaggeration
        gy *= exaggeration
    lx, ly, lz = light_direction(azimuth, elevation)
    with np.errstate(all="ignore"):  # the huge heights: inf / inf
        shade = (-gx * lx - gy * ly + lz) / np.sqrt(gx * gx + gy * gy + 1.0)
    return np.clip(shade, 0.0, 1.0).astype(np.float32)


@pytest.mark.parametrize("shape", [(23, 31), (1, 9), (9, 1), (2, 2), (1, 1)])
def test_kernel_is_the_numpy_formula(shape):
    rng = np.random.default_rng(8)
    z = rng.normal(0, 3, shape)
    flat = z.reshape(-1)
    flat[: min(3, flat.size)] = [np.nan, np.inf, -1e300][: min(3, flat.size)]
    for az, el, e in ((315, 45, 1.0), (10, 80, 3.5), (200, 5, 0.0)):
        with np.errstate(over="ignore"):  # -1e300 becomes -inf in float32
            z32 = z.astype(np.float32)
        for arg in (z, z32, z[::-1, ::-1]):
            got = lambert_shade(arg, az, el, e)
            want = _formula(arg, az, el, e)
            assert got.dtype == np.float32 and got.shape == shape
            assert np.array_equal(got, want, equal_nan=True)


def test_only_a_height_field_of_two_axes_is_shaded():
    for shape in ((5,), (4, 5, 1), (4, 5, 3)):
        with pytest.raises(ValueError) as e:
            lambert_shade(np.zeros(shape, np.float32))
        assert str(e.value) == f"height must be (H, W), got shape {shape}"
