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
    np.testing.assert_array_equal(quantize_node.spec.call(height=h, thresholds=[7.0]),
                                  [[0, 0], [1, 1]])
    img = np.array([[0.1, 0.9]], np.float32)
    np.testing.assert_array_equal(quantize_node.spec.call(image=img, count=2), [[0, 1]])
    with pytest.raises(InputDataError):
        quantize_node.spec.call()


def test_thresholds_strictly_ascending_and_an_input_refused_while_planning(tmp_path):
    from tests.nodes._plan import assert_refused, plan_error

    src = "  i: {type: sample_image, params: {size: 32}}\n"
    for bad in ("[0.5, 0.5]", "[0.6, 0.2]"):
        assert_refused(tmp_path, src + "  q: {type: quantize, in: {image: i}, "
                       f"params: {{thresholds: {bad}}}}}\n", "params.thresholds",
                       "strictly ascending")
        with pytest.raises(InputDataError):
            quantize(np.zeros((2, 2)), thresholds=[float(v) for v in bad[1:-1].split(",")])
    assert plan_error(tmp_path, src + "  q: {type: quantize, in: {image: i}, "
                      "params: {thresholds: [0.2, 0.6]}}\n") is None
    assert_refused(tmp_path, "  q: {type: quantize, params: {count: 3}}\n", "in.height",
                   "connect a height or an image")


def test_thresholds_closer_than_one_and_the_equal_ones():
    """Any strictly ascending thresholds are taken, however close; an equal pair or a
    descending one is refused with the thresholds named."""
    v = np.array([[0.0, 0.15, 0.2, 0.25, 0.3]])
    np.testing.assert_array_equal(quantize(v, [0.1, 0.2, 0.2001]), [[0, 1, 2, 3, 3]])
    for bad in ([0.1, 0.1], [0.3, 0.2], [0.1, 0.2, 0.15]):
        with pytest.raises(InputDataError) as e:
            quantize(v, bad)
        assert e.value.field == "thresholds"
        assert e.value.message == f"thresholds {bad} must be strictly ascending"


def test_non_finite_values_are_background_and_stay_out_of_the_range():
    v = np.array([[np.nan, 0.0, 1.0, 2.0, np.inf, -np.inf, 3.0]])
    lab = quantize(v, count=3)  # the finite range 0..3: thresholds 1 and 2
    np.testing.assert_array_equal(lab, [[0, 0, 1, 2, 0, 0, 2]])
    np.testing.assert_array_equal(quantize(v, [0.5]), [[0, 0, 1, 1, 0, 0, 1]])
    # nothing finite: every label 0
    np.testing.assert_array_equal(quantize(np.full((2, 2), np.nan), count=4), np.zeros((2, 2)))


def test_the_background_is_label_0_whatever_the_thresholds():
    v = np.array([[-5.0, 0.0, 5.0]])
    mask = np.array([[False, True, False]])
    lab = quantize(v, [-np.inf, -1.0, 1.0], mask=mask)
    np.testing.assert_array_equal(lab, [[0, 2, 0]])


def test_declared_defaults_and_bounds_at_their_edges():
    from graph.errors import ParamError
    from tests.nodes._run import run_node

    h = np.array([[0.0, 1.0, 2.0, 3.0]], np.float32)
    # the default: two equal bins over the foreground's range
    np.testing.assert_array_equal(run_node("quantize", {"height": h})["labels"], [[0, 0, 1, 1]])
    spec = quantize_node.spec
    for name, ok, bad in (("thresholds", [[-1e12, 1e12], list(range(255))],
                           [[-1e12 - 0.5], [1e12 + 0.5], list(range(256))]),
                          ("count", [1, 255], [0, 256])):
        for v in ok:
            assert spec.param(name).check(v) == v
        for v in bad:
            with pytest.raises(ParamError):
                spec.param(name).check(v)


def test_the_node_takes_its_thresholds_over_the_count():
    """Given thresholds, the node splits at them (the count is for no thresholds only)."""
    h = np.array([[0, 5], [10, 15]], np.float32)
    np.testing.assert_array_equal(quantize_node.spec.call(height=h, thresholds=[2.0], count=2),
                                  [[0, 1], [1, 1]])
    np.testing.assert_array_equal(quantize_node.spec.call(height=h, thresholds=[], count=4),
                                  [[0, 1], [2, 3]])
    mask = np.array([[False, True], [True, True]])
    np.testing.assert_array_equal(quantize_node.spec.call(height=h, mask=mask, count=2),
                                  [[0, 0], [1, 1]])  # the range of the foreground: 5..15


def test_the_function_s_defaults_are_the_node_s():
    from tests.nodes.classic._ref import assert_defaults_are_the_nodes

    assert_defaults_are_the_nodes(quantize, quantize_node,
                                  {"thresholds": "thresholds", "count": "count"})
