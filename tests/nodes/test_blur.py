"""nodes/blur.py: the truncated Gaussian blur of the bilateral filter's channels."""

import numpy as np
import pytest

from nodes import blur as bl


def reference(a: np.ndarray, sigma: float) -> np.ndarray:
    """The definition in float64: sum over the square window |k|_inf <= ceil(3 sigma) of the
    normalised Gaussian, zero outside the picture (an explicit sum of shifted copies)."""
    r = int(np.ceil(3.0 * sigma))
    k = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-k * k / (2.0 * sigma * sigma))
    g /= g.sum()
    h, w = a.shape
    pad = np.zeros((h + 2 * r, w + 2 * r))
    pad[r:r + h, r:r + w] = a
    out = np.zeros((h, w))
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            out += g[di + r] * g[dj + r] * pad[r + di:r + di + h, r + dj:r + dj + w]
    return out


def test_radius_is_ceil_three_sigma():
    """The window radius ceil(3 sigma), an int, for the sigmas of the node, numpy's floats and
    whole numbers; a sigma whose triple is whole gives that number, not one more."""
    for sigma, r in ((0.2, 1), (1.0, 3), (2, 6), (6.2, 19), (6.3, 19), (12.0, 36), (15.0, 45),
                     (np.float64(4.5), 14), (0.01, 1), (500.0, 1500)):
        got = bl.radius(sigma)
        assert got == r and type(got) is int


def test_taps_are_the_normalised_truncated_gaussian():
    for sigma in (0.2, 1.0, 6.3, 12.0):
        g, r = bl.taps(sigma)
        assert r == int(np.ceil(3.0 * sigma)) == bl.radius(sigma)
        assert g.shape == (r + 1,) and g.dtype == np.float32
        full = np.concatenate([g[:0:-1], g]).astype(np.float64)
        assert abs(full.sum() - 1.0) < 1e-6
        assert np.all(np.diff(g) < 0)  # decreasing away from the centre
        np.testing.assert_allclose(g[1:] / g[0], np.exp(-np.arange(1, r + 1) ** 2 /
                                                        (2 * sigma * sigma)), rtol=1e-6)


@pytest.mark.parametrize("shape,sigma", [((40, 53), 0.4), ((37, 64), 1.0), ((61, 29), 2.5),
                                         ((50, 71), 4.2), ((5, 7), 6.3), ((1, 30), 2.0),
                                         ((6, 9), 30.0), ((1, 1), 3.0)])
def test_blur_matches_the_definition(shape, sigma):
    """Odd and even radii, pictures narrower and shorter than the window (the taps beyond the
    picture left out), a single row, a single pixel: the two passes equal the 2-D sum of the
    definition to float32 rounding."""
    rng = np.random.default_rng(int(sigma * 10))
    a = rng.normal(0.0, 1.0, shape).astype(np.float32)
    got = bl.blur(a, sigma)
    want = reference(a.astype(np.float64), sigma)
    assert got.dtype == np.float32 and got.shape == a.shape
    assert np.abs(got - want).max() <= 2e-6 * np.abs(a).max()


def test_a_constant_picture_keeps_its_value_inside_and_loses_weight_at_the_border():
    a = np.ones((60, 60), np.float32)
    got = bl.blur(a, 3.0)
    g, r = bl.taps(3.0)
    assert np.abs(got[r:-r, r:-r] - 1.0).max() < 1e-6
    # at a corner the window holds the quarter of the kernel on the picture
    edge = float(g[0]) / 2.0 + 0.5
    assert abs(got[0, 0] - edge * edge) < 1e-6


def test_regions_give_the_floats_of_the_whole_picture():
    """A pixel blurred within any region that holds its window (the rest zero) gets the float
    it gets in the whole picture, whatever the region's offset and width (the vector loops
    and their scalar tails add in one order)."""
    rng = np.random.default_rng(5)
    h, w = 48, 90
    for sigma in (1.3, 3.0):
        g, r = bl.taps(sigma)
        a = np.zeros((h, w), np.float32)
        a[10:30, 20:60] = rng.normal(0.0, 1.0, (20, 40)).astype(np.float32)
        mid = np.zeros_like(a)
        bl.pass_rows(a, 0, h, 0, w, g, mid)
        whole = np.zeros_like(a)
        bl.pass_cols(mid, 0, h, 0, w, 0, h, g, whole)
        for c0 in range(0, 20 - r + 1, 3):
            for c1 in (60 + r, 61 + r, min(w, 67 + r)):
                part = np.zeros_like(a)
                bl.pass_rows(a, 5, 35, c0, c1, g, part)
                assert np.array_equal(part[10:30, c0:c1], mid[10:30, c0:c1])
                assert np.array_equal(part[:5], np.zeros((5, w), np.float32))  # rows not asked
        for t, u in ((10, 30), (12, 17), (29, 30)):
            i0, i1 = max(0, t - r), min(h, u + r)
            for c0, c1 in ((0, w), (20, 60), (21, 58), (33, 34)):
                out = np.empty((u - t, c1 - c0), np.float32)
                bl.pass_cols(mid, i0, i1, c0, c1, t, u, g, out)
                assert np.array_equal(out, whole[t:u, c0:c1])


def test_blur_rejects_what_it_cannot_blur_and_takes_empty_pictures():
    with pytest.raises(ValueError):
        bl.blur(np.zeros((2, 3, 4), np.float32), 1.0)
    for shape in ((0, 5), (4, 0), (0, 0)):
        assert bl.blur(np.zeros(shape, np.float32), 2.0).shape == shape


@pytest.mark.parametrize("sigma", [0.3, 0.5, 1.0, 1.3, 2.0])  # radii 1, 2, 3, 4, 6
def test_the_column_pass_adds_in_the_row_pass_s_order(sigma):
    """The module's order of float32 operations is one for both passes (the centre tap, then
    the taps in pairs, the last alone when r is odd): the column pass of a picture is, bit for
    bit, the row pass of its transpose, for odd and even radii and for pictures shorter than
    the window."""
    rng = np.random.default_rng(11)
    g, r = bl.taps(sigma)
    for h, w in ((23, 17), (r + 1, 9), (2, 5), (1, 4)):
        a = rng.normal(0.0, 1.0, (h, w)).astype(np.float32)
        down = np.empty_like(a)
        bl.pass_cols(a, 0, h, 0, w, 0, h, g, down)
        t = np.ascontiguousarray(a.T)
        across = np.empty_like(t)
        bl.pass_rows(t, 0, w, 0, h, g, across)
        assert np.array_equal(down, across.T), (h, w)
        # and both are the definition's sums along one axis, in float64 to float32 rounding
        k = np.arange(-r, r + 1)
        full = np.exp(-k * k / (2.0 * sigma * sigma))
        full /= full.sum()
        pad = np.zeros((h + 2 * r, w))
        pad[r:r + h] = a
        want = sum(full[d + r] * pad[r + d:r + d + h] for d in range(-r, r + 1))
        assert np.abs(down - want).max() <= 2e-6 * np.abs(a).max()
