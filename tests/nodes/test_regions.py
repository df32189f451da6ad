"""label4 against scipy.ndimage.label (the referee), and analytic cases."""

import numpy as np
import pytest
from scipy import ndimage

from nodes.regions import label4


@pytest.mark.parametrize("shape, p", [((1, 1), 1.0), ((1, 60), 0.5), ((60, 1), 0.5),
                                      ((37, 53), 0.45), ((256, 300), 0.55),
                                      ((1500, 1700), 0.5)])
def test_same_numbers_as_scipy(shape, p):
    rng = np.random.default_rng(shape[0] * 7919 + shape[1])
    mask = rng.random(shape) < p
    want, k = ndimage.label(mask)
    got, n = label4(mask)
    assert n == k
    assert got.dtype == np.int32 and got.shape == mask.shape
    np.testing.assert_array_equal(got, want)


def test_checkerboard_every_pixel_alone_in_raster_order():
    mask = (np.add.outer(np.arange(9), np.arange(11)) % 2) == 0
    lab, n = label4(mask)  # diagonal neighbours do not join under 4-connectivity
    assert n == mask.sum()
    np.testing.assert_array_equal(lab[mask], np.arange(1, n + 1))
    assert (lab[~mask] == 0).all()


def test_ring_is_one_region_and_its_hole_is_outside():
    mask = np.ones((7, 7), bool)
    mask[2:5, 2:5] = False
    lab, n = label4(mask)
    assert n == 1 and (lab[mask] == 1).all() and (lab[~mask] == 0).all()


def test_empty_and_non_contiguous_and_non_bool():
    assert label4(np.zeros((0, 4), bool))[1] == 0
    assert label4(np.zeros((3, 4), bool))[1] == 0
    a = np.zeros((8, 10))
    a[1, ::2] = 2.5  # five separate pixels in a strided view and as floats
    lab, n = label4(a[:, ::1])
    assert n == 5
    lab_t, n_t = label4(a.T)
    assert n_t == 5 and (lab_t[::2, 1] == np.arange(1, 6)).all()
    with pytest.raises(ValueError):
        label4(np.zeros((2, 2, 2), bool))
