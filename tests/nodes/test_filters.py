"""Gaussian blurs clipped to the picture: identical to the libraries' own for every kernel that
fits the picture, and a sigma far larger than the picture costs only a picture-wide kernel."""

from __future__ import annotations

import numpy as np

from nodes.filters import clipped_radius, cv_gaussian, gaussian


def test_small_sigmas_are_the_libraries_own():
    import cv2
    from scipy import ndimage

    rng = np.random.default_rng(3)
    a = rng.random((40, 56))
    for sigma in (0.5, 2.0, 6.0):
        for mode in ("nearest", "constant"):
            assert np.array_equal(gaussian(a, sigma, mode), ndimage.gaussian_filter(a, sigma,
                                                                                  mode=mode))
        f = a.astype(np.float32)
        assert np.array_equal(cv_gaussian(f, sigma, cv2.BORDER_REPLICATE),
                              cv2.GaussianBlur(f, (0, 0), sigma,
                                               borderType=cv2.BORDER_REPLICATE))
        u8 = (a * 255).astype(np.uint8)
        assert np.array_equal(cv_gaussian(u8, sigma, cv2.BORDER_REFLECT_101),
                              cv2.GaussianBlur(u8, (0, 0), sigma,
                                               borderType=cv2.BORDER_REFLECT_101))


def test_channels_are_blurred_separately():
    rng = np.random.default_rng(4)
    a = rng.random((20, 30, 3))
    out = gaussian(a, 2.0)
    for c in range(3):
        assert np.allclose(out[..., c], gaussian(a[..., c], 2.0))


def test_a_huge_sigma_is_a_picture_wide_kernel():
    import cv2

    assert clipped_radius(1e8, (30, 50)) == 50
    assert clipped_radius(2.0, (30, 50)) == 8
    rng = np.random.default_rng(5)
    a = rng.random((30, 50))
    wide = gaussian(a, 1e8)
    # a kernel of radius 50 and sigma 1e8 is a 101-tap box over the edge-extended picture
    r = 50
    pad = np.pad(a, r, mode="edge")
    box = np.cumsum(np.pad(pad, ((1, 0), (0, 0))), axis=0)
    rows = (box[2 * r + 1:] - box[:-2 * r - 1]) / (2 * r + 1)
    box = np.cumsum(np.pad(rows, ((0, 0), (1, 0))), axis=1)
    expect = ((box[:, 2 * r + 1:] - box[:, :-2 * r - 1]) / (2 * r + 1))
    assert np.allclose(wide, expect, atol=1e-9)
    f = a.astype(np.float32)
    out = cv_gaussian(f, 1e8, cv2.BORDER_REPLICATE)
    assert out.shape == f.shape and np.isfinite(out).all() and np.ptp(out) < 0.2 * np.ptp(f)


def test_opencv_s_kernel_is_kept_up_to_twice_the_longer_side_plus_one():
    """The clip is by the LONGER side, on a tall and on a wide picture (a kernel wider than
    the short side but within twice the long one is OpenCV's own), and the smallest kernels
    (3 taps: sigma 0.1 to 0.3 on floats, 0.1 to 0.4 on bytes) still blur."""
    import cv2

    rng = np.random.default_rng(6)
    for shape in ((40, 6), (6, 40)):
        f = rng.random(shape).astype(np.float32)
        u8 = (f * 255).astype(np.uint8)
        for a, sigma in ((f, 3.0), (f, 4.5), (u8, 4.0), (u8, 6.0)):
            # 25, 37, 25 and 37 taps: more than 2 x 6 + 1, at most 2 x 40 + 1
            own = cv2.GaussianBlur(a, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
            assert np.array_equal(cv_gaussian(a, sigma, cv2.BORDER_REPLICATE), own)
    f = rng.random((12, 15)).astype(np.float32)
    u8 = (f * 255).astype(np.uint8)
    for a, sigma in ((f, 0.25), (f, 0.3), (u8, 0.35), (u8, 0.4)):
        out = cv_gaussian(a, sigma, cv2.BORDER_REFLECT_101)
        own = cv2.GaussianBlur(a, (3, 3), sigma, borderType=cv2.BORDER_REFLECT_101)
        assert np.array_equal(out, own) and not np.array_equal(out, a)
    # below 3 taps there is nothing to blur: a copy
    for a, sigma in ((f, 0.05), (u8, 0.05)):
        out = cv_gaussian(a, sigma, cv2.BORDER_REFLECT_101)
        assert np.array_equal(out, a) and not np.shares_memory(out, a)


def test_a_sigma_that_is_not_finite_gives_a_copy():
    import cv2

    a = np.random.default_rng(8).random((9, 11)).astype(np.float32)
    for sigma in (float("inf"), float("nan")):
        out = cv_gaussian(a, sigma, cv2.BORDER_REPLICATE)
        assert np.array_equal(out, a) and not np.shares_memory(out, a)
