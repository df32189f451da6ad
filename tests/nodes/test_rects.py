"""Rectangles and points in pixels or as fractions of the picture ({frac: [...]})."""

from __future__ import annotations

import numpy as np
import pytest

from graph.errors import ParamError
from nodes import normal_ops as ops
from nodes.h_function import h_function
from nodes.normal_ops import edit_region, transfer_patch
from nodes.rects import point_pixels, rect_pixels
from tests.helpers import run_cli, sphere_normals, write_normal_png, write_recipe
from tests.nodes._plan import assert_refused, plan_error

SIZES = [(512, 512), (1102, 512), (512, 1102)]  # (H, W)


@pytest.mark.parametrize("shape", SIZES)
def test_fraction_rectangles_tile_the_picture_in_pixels(shape):
    H, W = shape
    cuts = [0.0, 0.13, 0.371, 0.5, 0.77, 1.0]
    cover = np.zeros((H, W), int)
    for x0, x1 in zip(cuts, cuts[1:]):
        for y0, y1 in zip(cuts, cuts[1:]):
            x, y, w, h = rect_pixels({"frac": [x0, y0, x1 - x0, y1 - y0]}, shape)
            assert w >= 1 and h >= 1 and x + w <= W and y + h <= H
            assert abs(x - x0 * W) <= 0.5 and abs(y - y0 * H) <= 0.5
            assert abs(x + w - x1 * W) <= 0.5 and abs(y + h - y1 * H) <= 0.5
            cover[y:y + h, x:x + w] += 1
    assert (cover == 1).all()  # no gap, no overlap
    assert rect_pixels({"frac": [0, 0, 1, 1]}, shape) == [0, 0, W, H]
    # a sliver still has a pixel, inside the picture
    assert rect_pixels({"frac": [0.9999, 0.9999, 0.0001, 0.0001]}, shape) == [W - 1, H - 1, 1, 1]


def test_the_form_not_the_values_picks_the_unit():
    assert rect_pixels([0, 0, 1, 1], (512, 1102)) == [0, 0, 1, 1]  # pixels: one pixel
    assert rect_pixels({"frac": [0, 0, 1, 1]}, (512, 1102)) == [0, 0, 1102, 512]
    assert point_pixels([1, 1], (512, 1102)) == [1, 1]
    assert point_pixels({"frac": [1, 1]}, (512, 1102)) == [1102, 512]
    assert point_pixels({"frac": [0.25, 0.5]}, (100, 30), integer=False) == [7.5, 50.0]
    decl = ops.edit_region_node.spec.param("region")
    assert decl.check([0, 0, 1, 1]) == [0, 0, 1, 1]
    assert decl.check({"frac": [0, 0, 1, 1]}) == {"frac": [0.0, 0.0, 1.0, 1.0]}
    assert decl.describe()["frac"] is True


@pytest.mark.parametrize("bad, says", [
    ({"frac": [0, 0, 1.5, 1]}, "0..1"), ({"frac": [0.5, 0, 0.6, 1]}, "leaves the picture"),
    ({"frac": [0.1, 0.1, 0, 0.5]}, "w > 0"), ({"frac": [0, 0, 1]}, "4 numbers"),
    ({"frac": [True, 0, 1, 1]}, "0..1"), ({"frac": "all"}, "4 numbers"),
    ({"fraction": [0, 0, 1, 1]}, "{frac: [...]}"), ({"frac": [0, 0, 1, 1], "px": 1}, "keys"),
])
def test_bad_fractions_are_refused(bad, says):
    with pytest.raises(ParamError) as info:
        ops.edit_region_node.spec.param("region").check(bad)
    assert says in str(info.value)


def test_a_param_without_frac_refuses_the_mapping():
    from nodes.labels import quantize_node

    with pytest.raises(ParamError):
        quantize_node.spec.param("thresholds").check({"frac": [0.5]})


@pytest.mark.parametrize("shape", SIZES)
def test_edit_region_fraction_lands_on_the_same_part_at_any_size(shape):
    H, W = shape
    n = np.zeros((H, W, 3), np.float32)
    n[..., 0] = 0.6
    n[..., 2] = 0.8
    out = edit_region(n, None, op="flatten", strength=1.0, blend=0.0,
                      region={"frac": [0.25, 0.371, 0.5, 0.629]})
    edited = np.abs(out[..., 2] - 1.0) < 1e-6
    rows, cols = np.flatnonzero(edited.any(1)), np.flatnonzero(edited.any(0))
    assert rows[0] == round(0.371 * H) and rows[-1] == H - 1
    assert cols[0] == round(0.25 * W) and cols[-1] == round(0.75 * W) - 1
    assert edited.sum() == (H - round(0.371 * H)) * (round(0.75 * W) - round(0.25 * W))
    # the inverted node edits exactly the rest
    inv = ops.edit_region_node.spec.call(normals=n, mask=None, op="flatten", sigma=8.0, strength=1.0, blend=0.0,
                               sigma_s=0.9, region={"frac": [0.25, 0.371, 0.5, 0.629]},
                               invert=True)
    assert np.array_equal(np.abs(inv[..., 2] - 1.0) < 1e-6, ~edited)


@pytest.mark.parametrize("shape", SIZES)
def test_transfer_patch_fractions(shape):
    H, W = shape
    base = np.zeros((H, W, 3), np.float32)
    base[..., 2] = 1.0
    yy, xx = np.mgrid[0:H, 0:W]
    detail = np.stack([np.sin(xx * 0.3) * 0.3, np.cos(yy * 0.2) * 0.3,
                       np.ones((H, W))], -1).astype(np.float32)
    detail /= np.linalg.norm(detail, axis=-1, keepdims=True)
    out = transfer_patch(base, detail, None, source={"frac": [0.1, 0.2, 0.3, 0.4]},
                         target={"frac": [0.6, 0.5]}, mode="overlay")
    px = transfer_patch(base, detail, None, source=rect_pixels({"frac": [0.1, 0.2, 0.3, 0.4]},
                                                              detail.shape),
                        target=[round(0.6 * W), round(0.5 * H)], mode="overlay")
    assert np.array_equal(out, px)
    changed = np.any(out != base, axis=-1)
    rows, cols = np.flatnonzero(changed.any(1)), np.flatnonzero(changed.any(0))
    assert cols[0] == round(0.6 * W) and rows[0] == round(0.5 * H)
    assert cols[-1] - cols[0] + 1 == round(0.4 * W) - round(0.1 * W)


@pytest.mark.parametrize("shape", SIZES[:2])
def test_h_function_dome_centre_as_fraction(shape):
    H, W = shape
    h = h_function((H, W), "dome", center={"frac": [0.25, 0.75]}, radius=50.0, height=2.0)
    r, c = np.unravel_index(np.argmax(h), h.shape)
    assert abs(c + 0.5 - 0.25 * W) <= 1 and abs(r + 0.5 - 0.75 * H) <= 1


def test_fraction_rectangles_checked_while_planning(tmp_path):
    src = "  s: {type: sample, params: {size: 32}}\n"
    er = "  e: {type: edit_region, in: {normals: s.normals}, "
    assert plan_error(tmp_path, src + er + "params: {region: {frac: [0, 0, 1, 1]}}}\n") is None
    assert_refused(tmp_path, src + er + "params: {region: {frac: [0.5, 0, 0.6, 1]}}}\n",
                   "node 'e'", "params.region", "leaves the picture")
    tp = "  t: {type: transfer_patch, in: {base: s.normals, detail: s.normals}, "
    assert plan_error(tmp_path, src + tp + "params: {source: {frac: [0, 0, 0.5, 0.5]}, "
                      "target: {frac: [0.5, 0.5]}}}\n") is None
    assert_refused(tmp_path, src + tp + "params: {target: {frac: [0.5, 1.5]}}}\n",
                   "params.target")


def test_one_recipe_with_a_fraction_region_on_two_picture_sizes(tmp_path, capsys):
    """The same recipe and --set, on a square and on a tall picture: the flattened rows are the
    same fraction of each picture."""
    for h, w in ((64, 64), (138, 64)):
        n, mask = sphere_normals(h, w, radius=0.49 * w)
        write_normal_png(tmp_path / f"n{h}.png", n)
        recipe = write_recipe(tmp_path, f"""
            version: 1
            nodes:
              src: {{type: load_normals, params: {{path: n{h}.png}}}}
              e: {{type: edit_region, in: {{normals: src}},
                  params: {{op: flatten, blend: 0, region: [0, 0, 1, 1]}}}}
            outputs: {{out.npy: e}}
            """, f"r{h}.yaml")
        out = tmp_path / f"out{h}"
        code, _, err = run_cli(["run", recipe, "--out", out, "--no-cache", "-q", "--set",
                                "e.region={frac: [0, 0.5, 1, 0.5]}"], capsys)
        assert code == 0, err
        res = np.load(out / "out.npy")
        flat = np.abs(res[..., 2] - 1.0) < 1e-6
        fg = np.linalg.norm(res, axis=-1) > 0.5
        tilted = fg & ~flat
        # every foreground pixel of the lower half is flat, and the tilted ones are above it
        assert flat[h // 2:][fg[h // 2:]].all()
        assert np.flatnonzero(tilted.any(1)).max() < h // 2


def test_a_sliver_anywhere_is_one_pixel_where_it_starts():
    """A fraction rectangle narrower than a pixel (its corners round to the same column or
    row) is one pixel wide or tall at round(x W), at the left edge, in the middle or at the
    far edge; a point's fractions round the same way."""
    for shape in ((40, 50), (7, 3)):
        H, W = shape
        for x in (0.0, 0.3, 0.5, 0.999):
            for y in (0.0, 0.45, 0.999):
                got = rect_pixels({"frac": [x, y, 1e-4, 1e-4]}, shape)
                want_x, want_y = min(round(x * W), W - 1), min(round(y * H), H - 1)
                assert got == [want_x, want_y, 1, 1], (shape, x, y)
        # as wide as asked when that is more than a pixel
        assert rect_pixels({"frac": [0.5, 0.0, 0.5, 1e-4]}, shape) == [round(W / 2), 0,
                                                                     W - round(W / 2), 1]


def test_points_are_whole_pixels_by_default_and_floats_for_a_centre():
    """A corner (the default) is whole pixels, ints, in both forms; a centre keeps floats,
    in both forms; None stays None."""
    shape = (40, 30)
    for point in ([3, 4], [3.7, 4.2], {"frac": [0.25, 0.5]}):
        got = point_pixels(point, shape)
        assert all(type(v) is int for v in got), point
    assert point_pixels([3.7, 4.2], shape) == [3, 4]
    assert point_pixels({"frac": [0.25, 0.5]}, shape) == [8, 20]  # round(7.5) = 8
    centre = point_pixels([3, 4], shape, integer=False)
    assert centre == [3.0, 4.0] and all(type(v) is float for v in centre)
    assert point_pixels({"frac": [0.1, 0.7]}, shape, integer=False) == [0.1 * 30, 0.7 * 40]
    assert point_pixels(None, shape) is None and rect_pixels(None, shape) is None
    assert rect_pixels([1.9, 2, 3, 4.5], shape) == [1, 2, 3, 4]
