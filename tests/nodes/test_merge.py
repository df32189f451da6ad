"""merge_heights: placement and the four modes against numpy."""

from __future__ import annotations

import numpy as np
import pytest

from graph.context import null_context
from graph.errors import InputDataError
from nodes.merge import merge_heights, merge_heights_node


def _fields():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(40, 60)).astype(np.float32)
    b = rng.normal(size=(10, 16)).astype(np.float32)
    return a, b


@pytest.mark.parametrize("mode, op", [("add", np.add), ("subtract", np.subtract),
                                      ("max", np.maximum), ("min", np.minimum)])
def test_modes_at_whole_pixel_placement_match_numpy(mode, op):
    a, b = _fields()
    # b at its own size (16 of 60 columns), its centre at (30, 20): columns 22..37, rows 15..24
    out = merge_heights(a, b, mode, offset=(0.5, 0.5), scale=16 / 60)
    want = a.astype(np.float64).copy()
    want[15:25, 22:38] = op(want[15:25, 22:38], b.astype(np.float64))
    np.testing.assert_allclose(out, want.astype(np.float32), atol=1e-6)
    assert out.dtype == np.float32 and out.shape == a.shape


def test_offset_moves_b_and_the_parts_outside_a_are_dropped():
    a, b = _fields()
    # centre at x = 0, y = 0: only b's lower right quarter (rows 5.., columns 8..) lands
    out = merge_heights(a, b, "add", offset=(0.0, 0.0), scale=16 / 60)
    want = a.astype(np.float64).copy()
    want[0:5, 0:8] += b[5:, 8:]
    np.testing.assert_allclose(out, want, atol=1e-6)


def test_mask_limits_where_b_acts():
    a, b = _fields()
    mask = np.zeros(b.shape, bool)
    mask[2:6, 3:9] = True
    out = merge_heights(a, b, "max", scale=16 / 60, mask=mask)
    want = a.astype(np.float64).copy()
    sub = want[15:25, 22:38]
    sub[mask] = np.maximum(sub[mask], b[mask])
    np.testing.assert_allclose(out, want, atol=1e-6)


def test_scale_doubles_the_picture_and_the_heights():
    a = np.zeros((40, 40), np.float32)
    b = np.zeros((10, 10), np.float32)
    b[3:7, 3:7] = 2.0  # a plateau 4 px wide, 2 px high
    out = merge_heights(a, b, "add", scale=0.5)  # b becomes 20 px wide: k = 2
    # the plateau lands on 8 x 8 px (rows and columns 16..23 at full height, the interior)
    np.testing.assert_allclose(out[17:23, 17:23], 4.0, atol=1e-6)
    assert out[:10].max() == 0 and out[:, :10].max() == 0 and out[30:].max() == 0
    # volume scales by k^3 (area k^2, heights k)
    assert out.sum() == pytest.approx(8 * b.sum(), rel=0.02)


def test_node_and_errors():
    a, b = _fields()
    ctx = null_context()
    out = merge_heights_node(a, b, np.zeros(b.shape, bool), "add", [0.5, 0.5], 0.5, ctx)
    np.testing.assert_array_equal(out, a)
    assert ctx.warnings and "empty" in ctx.warnings[-1]
    with pytest.raises(InputDataError) as e:
        merge_heights(a, b, "add", mask=np.ones((3, 3), bool))
    assert e.value.field == "mask"
    spec = merge_heights_node.spec
    assert {p.name for p in spec.params} == {"mode", "offset", "scale"}
    for p in spec.params:
        if p.kind in ("float", "list"):
            assert p.ge is not None and p.le is not None


def test_an_unknown_mode_is_refused_with_its_name():
    a, b = _fields()
    with pytest.raises(InputDataError) as e:
        merge_heights(a, b, "average")
    assert e.value.field == "mode" and e.value.message == "unknown mode 'average'"


def test_a_mask_of_another_size_is_refused_naming_both_sizes():
    a, b = _fields()  # b is 16 wide, 10 tall
    with pytest.raises(InputDataError) as e:
        merge_heights(a, b, "add", mask=np.ones((4, 7), bool))
    assert e.value.message == "mask is 7x4 but b is 16x10: the mask belongs to b"


def test_non_finite_heights_of_b_are_placed_as_zero():
    """A NaN or infinite height of b adds nothing (it is placed as 0), so the merge stays
    finite; the rest of b lands as usual."""
    a, b = _fields()
    bad = b.copy()
    bad[2, 3], bad[5, 9], bad[7, 1] = np.nan, np.inf, -np.inf
    zeroed = b.copy()
    zeroed[2, 3] = zeroed[5, 9] = zeroed[7, 1] = 0.0
    for mode in ("add", "max"):
        out = merge_heights(a, bad, mode, scale=16 / 60)
        assert np.isfinite(out).all()
        assert np.array_equal(out, merge_heights(a, zeroed, mode, scale=16 / 60))


def test_declared_defaults_and_bounds_at_their_edges():
    """Through the declaration, as a recipe runs it: add, b's centre at the middle of a, b as
    wide as a (so b of a's size lands on a pixel for pixel); offsets -1..2, scales 0.01..100."""
    from graph.errors import ParamError
    from tests.nodes._run import run_node

    a, _ = _fields()
    b = np.random.default_rng(9).normal(size=a.shape).astype(np.float32)
    out = run_node("merge_heights", {"a": a, "b": b})["height"]
    np.testing.assert_allclose(out, a.astype(np.float64) + b, atol=1e-6)
    spec = merge_heights_node.spec
    for name, ok, bad in (("scale", [0.01, 1.0, 100.0], [0.01 - 1e-9, 100.0 + 1e-9, 0.0]),
                          ("offset", [[-1.0, 2.0], [0.5, 0.5]],
                           [[-1.0 - 1e-9, 0.5], [0.5, 2.0 + 1e-9], [0.5]])):
        for v in ok:
            assert spec.param(name).check(v) == v
        for v in bad:
            with pytest.raises(ParamError):
                spec.param(name).check(v)


def test_the_node_reports_its_one_step_of_progress():
    from graph.context import Context

    a, b = _fields()
    seen = []
    ctx = Context(node="m", quiet=True, on_progress=lambda *p: seen.append(p))
    merge_heights_node(a, b, None, "add", [0.5, 0.5], 16 / 60, ctx)
    assert seen and seen[-1] == ("m", 1, 1)
