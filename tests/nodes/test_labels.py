"""quantize: label images (layers) by thresholds."""

from __future__ import annotations

import numpy as np
import pytest

from graph.errors import InputDataError
from nodes.labels import quantize, quantize_node


def test_thresholds():
    v = np.array([[0.0, 1.0, 1.5], [2.0, 3.0, -1.0]])
    lab = quantize(v, [1.0, 2.5])
    np.testing.assert_array_equal(lab, [[0, 1, 1], [1, 2, 0]])
    assert lab.dtype == np.int32
    with pytest.raises(InputDataError):
        quantize(v, [2.0, 1.0])


def test_equal_bins_over_the_foreground_and_background_zero():
    v = np.linspace(0, 9, 10)[None, :].repeat(2, 0)
    mask = np.ones_like(v, bool)
    mask[:, 0] = False
    lab = quantize(v, count=3, mask=mask)  # foreground range 1..9: bins at 11/3 and 19/3
    np.testing.assert_array_equal(lab[0], [0, 0, 0, 0, 1, 1, 1, 2, 2, 2])


def test_node_takes_height_or_image():
    h = np.array([[0, 5], [10, 15]], np.float32)
    np.testing.assert_array_equal(quantize_node(height=h, thresholds=[7.0]), [[0, 0], [1, 1]])
    img = np.array([[0.1, 0.9]], np.float32)
    np.testing.assert_array_equal(quantize_node(image=img, count=2), [[0, 1]])
    with pytest.raises(InputDataError):
        quantize_node()
