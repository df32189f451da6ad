"""h_function: the auxiliary base function h(u, v) of every kind."""

from __future__ import annotations

import numpy as np
import pytest

from graph.errors import InputDataError
from nodes.h_function import h_function, h_function_node


def test_constant_and_size_from_any_input():
    like = np.zeros((6, 9, 3), np.float32)
    h = h_function_node.spec.call(like=like, kind="constant", value=2.5)
    assert h.shape == (6, 9) and h.dtype == np.float32 and np.all(h == 2.5)
    assert h_function_node.spec.call(mask=np.ones((4, 7), bool)).shape == (4, 7)
    assert h_function_node.spec.call(image=np.zeros((5, 3), np.float32)).shape == (5, 3)
    assert h_function_node.spec.call(width=8, height_px=3).shape == (3, 8)
    with pytest.raises(InputDataError):
        h_function_node.spec.call()


def test_ramp_direction_and_extent():
    h = h_function((10, 20), "ramp", angle=0, low=1, high=5)
    assert np.allclose(h[:, 0], 1) and np.allclose(h[:, -1], 5)
    assert np.all(np.diff(h, axis=1) > 0) and np.allclose(np.diff(h, axis=0), 0)
    up = h_function((10, 20), "ramp", angle=90, low=0, high=1)  # y up: high at row 0
    assert np.allclose(up[0], 1) and np.allclose(up[-1], 0)
    mask = np.zeros((10, 20), bool)
    mask[2:8, 5:15] = True  # the ramp spans the foreground, 0 outside
    hm = h_function((10, 20), "ramp", angle=0, low=2, high=4, mask=mask)
    assert np.allclose(hm[mask].min(), 2) and np.allclose(hm[mask].max(), 4)
    assert np.all(hm[~mask] == 0)
    diag = h_function((30, 30), "ramp", angle=45)
    assert diag[-1, 0] == pytest.approx(0) and diag[0, -1] == pytest.approx(1)


def test_dome_is_the_semisphere():
    H, W = 40, 60
    h = h_function((H, W), "dome", height=10, radius=15, center=[30, 20])
    yy, xx = np.mgrid[:H, :W] + 0.5
    r2 = (xx - 30) ** 2 + (yy - 20) ** 2
    expect = np.where(r2 < 225, 10 * np.sqrt(np.clip(1 - r2 / 225, 0, None)), 0)
    np.testing.assert_allclose(h, expect, atol=1e-12)
    d = h_function((H, W), "dome", height=3)  # defaults: centre, radius min(W, H) / 2 = 20
    assert d.max() == pytest.approx(3, rel=1e-3) and d[0, 0] == 0 and d[20, 0] == 0


def test_steps_levels_per_label():
    labels = np.array([[0, 1, 2], [2, 1, 0]], np.int32)
    h = h_function((2, 3), "steps", labels=labels, levels=[5, -1, 7])
    np.testing.assert_array_equal(h, [[5, -1, 7], [7, -1, 5]])
    h = h_function((2, 3), "steps", labels=labels, height=4)  # no levels: k * height
    np.testing.assert_array_equal(h, labels * 4)
    with pytest.raises(InputDataError) as e:
        h_function((2, 3), "steps", labels=labels, levels=[1, 2])
    assert e.value.field == "levels"
    with pytest.raises(InputDataError):
        h_function((2, 3), "steps")


def test_image_kind_uses_grey_scaled():
    rgb = np.zeros((2, 2, 3), np.float32)
    rgb[0, 0] = 1
    rgb[1, 1] = [0, 1, 0]
    h = h_function((2, 2), "image", image=rgb, scale=10)
    assert h[0, 0] == pytest.approx(10) and h[1, 1] == pytest.approx(5.87) and h[0, 1] == 0
    g = h_function((2, 2), "image", image=np.full((2, 2), 0.5, np.float32), scale=2)
    assert np.allclose(g, 1)


def test_blur_smooths_but_does_not_leak_the_background():
    labels = np.zeros((40, 40), np.int32)
    labels[:, 20:] = 1
    sharp = h_function((40, 40), "steps", labels=labels, levels=[0, 10])
    soft = h_function((40, 40), "steps", labels=labels, levels=[0, 10], blur=3)
    assert np.abs(np.diff(soft, axis=1)).max() < 0.5 * np.abs(np.diff(sharp, axis=1)).max()
    assert soft[:, 0].max() < 1e-3 and soft[:, -1].min() > 10 - 1e-3
    mask = np.zeros((40, 40), bool)
    mask[10:30, 10:30] = True
    c = h_function((40, 40), "constant", value=4, blur=5, mask=mask)
    assert np.allclose(c[mask], 4) and np.all(c[~mask] == 0)


def test_param_combinations_refused_while_planning(tmp_path):
    from tests.nodes._plan import assert_refused, plan_error

    lab = "  l: {type: quantize, in: {image: i}}\n"
    src = "  i: {type: sample_image, params: {size: 32}}\n"
    assert_refused(tmp_path, src + "  h: {type: h_function, in: {image: i}, "
                   "params: {kind: steps}}\n", "node 'h'", "in.labels", "kind steps")
    assert plan_error(tmp_path, src + lab + "  h: {type: h_function, in: {labels: l}, "
                      "params: {kind: steps, levels: [0, 1]}}\n") is None
    assert_refused(tmp_path, src + lab + "  h: {type: h_function, in: {labels: l}, "
                   "params: {kind: image}}\n", "in.image", "kind image")
    assert_refused(tmp_path, "  h: {type: h_function, params: {kind: dome}}\n",
                   "params.width", "width and height_px")
    assert_refused(tmp_path, "  h: {type: h_function, params: {width: 10}}\n",
                   "params.height_px")
    assert plan_error(tmp_path, "  h: {type: h_function, params: {width: 10, height_px: 5}}\n"
                      ) is None
    # too few levels for the labels is known only when the labels are
    with pytest.raises(InputDataError) as e:
        h_function_node.spec.call(labels=np.array([[0, 2]], np.int32), kind="steps",
                                  levels=[0, 1])
    assert e.value.field == "levels"


def test_size_above_the_pixel_limit_is_refused():
    from graph.context import Context

    with pytest.raises(InputDataError) as e:
        h_function_node.spec.call(width=1_000_000, height_px=1_000_000)
    assert e.value.field == "width" and "limit" in str(e.value)
    ctx = Context(max_pixels=100)
    assert h_function_node.spec.call(width=10, height_px=10, ctx=ctx).shape == (10, 10)
    with pytest.raises(InputDataError):
        h_function_node.spec.call(width=11, height_px=10, ctx=ctx)


def test_like_takes_the_size_of_any_map():
    """docs/nodes.md: "size from the connected input": like is of type any."""
    from graph.registry import default_registry
    from graph.types import ANY, Mesh

    assert default_registry().get("h_function").input("like").type == ANY
    for like in (np.zeros((6, 9), np.float32),            # a height
                 np.zeros((6, 9), bool),                  # a mask
                 np.zeros((6, 9, 3), np.float32),         # normals
                 np.zeros((6, 9), np.int32)):             # labels
        h = h_function_node.spec.call(like=like, kind="dome", height=2.0)
        assert h.shape == (6, 9) and h.max() == pytest.approx(2.0, rel=0.05)
    mesh = Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    with pytest.raises(InputDataError) as e:
        h_function_node.spec.call(like=mesh)
    assert e.value.field == "like"


@pytest.mark.parametrize("port", ["height", "mask", "normals"])
def test_like_connected_to_a_height_a_mask_or_normals_runs(tmp_path, capsys, port):
    from tests.helpers import run_cli, write_recipe

    recipe = write_recipe(tmp_path, f"""
        version: 1
        nodes:
          s: {{type: sample, params: {{name: torus, size: 40}}}}
          h: {{type: h_function, in: {{like: s.{port}}}, params: {{kind: ramp, high: 3}}}}
        outputs:
          h.npy: h
          s.npy: s.{port}
        """)
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / "out", "--no-cache", "-q"],
                           capsys)
    assert code == 0, err
    h = np.load(tmp_path / "out" / "h.npy")
    src = np.load(tmp_path / "out" / "s.npy")
    assert h.shape[1] == 40 and h.shape == src.shape[:2]
    assert h[:, 0].max() == pytest.approx(0, abs=1e-6) and h[:, -1].min() == pytest.approx(3)


def test_declared_defaults_of_each_kind():
    """Through the declaration, as a recipe runs it: constant 0; a ramp from 0 to 1 toward +x;
    a dome of height 1 centred on the image with radius min(W, H) / 2; steps of 1 per label;
    the grey image itself; no blur."""
    from tests.nodes._run import run_node

    like = np.zeros((6, 10), np.float32)
    h = run_node("h_function", {"like": like})["height"]
    assert h.shape == (6, 10) and h.dtype == np.float32 and np.all(h == 0)
    r = run_node("h_function", {"like": like}, kind="ramp")["height"]
    assert np.allclose(r[:, 0], 0) and np.allclose(r[:, -1], 1) and np.allclose(r[0], r[-1])
    d = run_node("h_function", {"like": np.zeros((8, 12))}, kind="dome")["height"]
    np.testing.assert_allclose(d, d[::-1, ::-1], atol=1e-7)  # centred
    yy, xx = np.mgrid[:8, :12] + 0.5
    expect = np.sqrt(np.clip(1 - ((xx - 6) ** 2 + (yy - 4) ** 2) / 16, 0, None))
    np.testing.assert_allclose(d, expect, atol=1e-6)  # radius 4 = min(12, 8) / 2, height 1
    lab = np.array([[0, 1], [2, 3]], np.int32)
    s = run_node("h_function", {"labels": lab}, kind="steps")["height"]
    np.testing.assert_array_equal(s, lab)
    img = np.array([[0.0, 0.25], [0.5, 1.0]], np.float32)
    g = run_node("h_function", {"image": img}, kind="image")["height"]
    np.testing.assert_allclose(g, img)
    step = np.zeros((5, 8), np.int32)
    step[:, 4:] = 1
    sharp = run_node("h_function", {"labels": step}, kind="steps")["height"]
    np.testing.assert_array_equal(sharp, step)  # blur 0: untouched


def test_declared_bounds_at_their_edges():
    from graph.errors import ParamError
    from graph.registry import default_registry

    spec = default_registry().get("h_function")
    for name, ok, bad in (("blur", [0.0, 0.5, 1000.0], [-1e-9, 1000.001]),
                          ("radius", [1e-9, None, 1e6], [0.0, -1.0, 1e6 + 1]),
                          ("angle", [-360.0, 360.0], [-360.001, 360.001]),
                          ("width", [0, 3, 16384], [-1, 16385]),
                          ("height_px", [0, 3, 16384], [-1, 16385]),
                          ("center", [None, [-1e6, 1e6], {"frac": [0.25, 1.0]}],
                           [[-1e6 - 1, 0], [0, 1e6 + 1], [1, 2, 3]])):
        for v in ok:
            assert spec.param(name).check(v) == v
        for v in bad:
            with pytest.raises(ParamError):
                spec.param(name).check(v)


def test_a_ramp_over_a_single_point_is_its_middle():
    mask = np.zeros((5, 7), bool)
    mask[2, 3] = True
    h = h_function((5, 7), "ramp", low=2, high=6, mask=mask)
    assert h[2, 3] == 4 and np.count_nonzero(h) == 1
    col = h_function((4, 1), "ramp", angle=0, low=-1, high=3)  # one column: no extent along x
    np.testing.assert_array_equal(col, np.ones((4, 1)))


def test_a_ramp_is_linear_in_the_position_along_its_direction():
    h = h_function((9, 17), "ramp", angle=30, low=0, high=1)
    a = np.deg2rad(30)
    yy, xx = np.mgrid[:9, :17] + 0.5
    s = np.cos(a) * xx - np.sin(a) * yy
    np.testing.assert_allclose(h, (s - s.min()) / (s.max() - s.min()), atol=1e-12)


def test_steps_outside_the_mask_take_the_last_level():
    lab = np.array([[0, 5], [1, 9]], np.int32)
    mask = np.array([[True, False], [True, False]])
    h = h_function((2, 2), "steps", labels=lab, levels=[3, 7], mask=mask)
    np.testing.assert_array_equal(h, [[3, 0], [7, 0]])
    with pytest.raises(InputDataError) as e:
        h_function((2, 2), "steps", labels=np.array([[0, -1], [1, 1]]), levels=[1, 2])
    assert e.value.field == "labels"
    empty = h_function((2, 2), "steps", labels=lab, mask=np.zeros((2, 2), bool))
    np.testing.assert_array_equal(empty, np.zeros((2, 2)))


def test_an_unknown_kind_is_a_programming_error():
    with pytest.raises(ValueError, match="unknown kind 'spiral'"):
        h_function((3, 3), "spiral")


def test_a_size_needs_both_width_and_height():
    from tests.nodes._run import run_node

    for w, hpx in ((5, 0), (0, 5)):
        with pytest.raises(InputDataError) as e:
            run_node("h_function", {}, width=w, height_px=hpx)
        assert e.value.field == "like"
    assert run_node("h_function", {}, width=5, height_px=2)["height"].shape == (2, 5)
    for bad in (np.zeros((0, 4)), np.zeros((4, 0)), np.zeros(4), 3.0):
        with pytest.raises(InputDataError) as e:
            run_node("h_function", {"like": bad})
        assert e.value.field == "like"


def test_a_blur_below_one_pixel_still_blurs():
    lab = np.zeros((12, 12), np.int32)
    lab[:, 6:] = 1
    sharp = h_function((12, 12), "steps", labels=lab, levels=[0, 8])
    for sigma in (0.5, 0.9):
        soft = h_function((12, 12), "steps", labels=lab, levels=[0, 8], blur=sigma)
        assert 0 < soft[0, 5] < 8 and 0 < soft[0, 6] < 8 and soft[0, 5] < soft[0, 6]
        assert np.abs(soft - sharp).max() < 8 and np.allclose(soft[:, 0], 0, atol=1e-6)


def test_the_pixel_limit_message_counts_the_pixels_asked_for():
    from graph.context import Context

    ctx = Context(max_pixels=100)
    for w, hpx in ((11, 10), (3, 40)):
        with pytest.raises(InputDataError) as e:
            h_function_node.spec.call(width=w, height_px=hpx, ctx=ctx)
        assert e.value.message == (f"{w} x {hpx} is {w * hpx} pixels, more than the limit "
                                   f"of 100")
        assert e.value.field == "width"
    assert h_function_node.spec.call(width=4, height_px=25, ctx=ctx).shape == (25, 4)


def test_the_size_comes_from_the_first_two_axes_only():
    """Whatever follows H x W (channels, none of them, more axes) does not enter the size,
    nor refuses the map."""
    for like in (np.zeros((4, 5, 0)), np.zeros((4, 5, 3, 0)), np.zeros((4, 5, 1), bool)):
        h = h_function_node.spec.call(like=like, kind="constant", value=1.5)
        assert h.shape == (4, 5) and np.all(h == 1.5)


def test_height_valued_params_are_bounded_by_a_million_pixels():
    from graph.errors import ParamError
    from graph.registry import default_registry

    spec = default_registry().get("h_function")
    for name in ("value", "low", "high", "height", "scale"):
        for v in (-1e6, 0.0, 1e6):
            assert spec.param(name).check(v) == v
        for v in (-1e6 - 1e-3, 1e6 + 1e-3):
            with pytest.raises(ParamError):
                spec.param(name).check(v)
    levels = spec.param("levels")
    assert levels.check([-1e6, 1e6]) == [-1e6, 1e6] and levels.check(list(range(256)))
    for bad in ([1e6 + 1e-3], [-1e6 - 1e-3], list(range(257))):
        with pytest.raises(ParamError):
            levels.check(bad)
