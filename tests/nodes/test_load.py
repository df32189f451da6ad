"""The loaders on real files from ../shared/data and on files made here with known content."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from graph.context import Context
from graph.errors import InputFileError
from nodes.imageio import write_exr, write_png
from nodes.load import (decode_normals, load_height, load_image, load_labels, load_mask,
                        load_normals)
from tests.helpers import sphere_normals, write_normal_png

CTX = Context(quiet=True)


def _ctx(max_pixels=100_000_000):
    return Context(quiet=True, max_pixels=max_pixels)


@pytest.mark.parametrize("name", ["Fig5_owl", "Fig4_reading", "supp_vase", "diligent_cat"])
def test_real_normal_maps_with_masks(shared_data, name):
    folder = shared_data / "normals" / name
    out = load_normals(str(folder / "normal_map.png"), str(folder / "mask.png"), "opengl", CTX)
    n, m = out["normals"], out["mask"]
    assert n.dtype == np.float32 and n.shape[:2] == m.shape
    length = np.linalg.norm(n, axis=2)
    np.testing.assert_allclose(length[m], 1.0, atol=1e-5)
    assert (n[~m] == 0).all()
    assert m.mean() > 0.05
    # the maps face the viewer: nz is positive on the foreground on average
    assert n[m, 2].mean() > 0.3
    # independent decoding of one foreground pixel: c / c_max * 2 - 1 in RGB order (some of
    # these maps are 8-bit, others 16-bit)
    import cv2

    raw = cv2.imread(str(folder / "normal_map.png"), cv2.IMREAD_UNCHANGED)[:, :, 2::-1]
    iy, ix = np.argwhere(m)[len(np.argwhere(m)) // 2]
    v = raw[iy, ix].astype(np.float64) / np.iinfo(raw.dtype).max * 2 - 1
    np.testing.assert_allclose(n[iy, ix], v / np.linalg.norm(v), atol=1e-5)


def test_directx_flips_green(tmp_path):
    n, m = sphere_normals(16, 16)
    write_normal_png(tmp_path / "n.png", n, bits=16)
    gl = load_normals(str(tmp_path / "n.png"), None, "opengl", CTX)["normals"]
    dx = load_normals(str(tmp_path / "n.png"), None, "directx", CTX)["normals"]
    np.testing.assert_allclose(gl[..., 1], -dx[..., 1])
    np.testing.assert_allclose(gl[m], n[m], atol=1e-4)  # 16-bit round trip


def test_background_rules():
    raw = np.zeros((1, 4, 4), np.uint8)
    raw[0, 0] = [128, 128, 255, 255]  # +z, opaque: foreground
    raw[0, 1] = [128, 128, 255, 0]  # transparent: background
    raw[0, 2] = [128, 128, 128, 255]  # mid grey, length ~0: background
    raw[0, 3] = [0, 0, 0, 255]  # black, length sqrt(3) > 1.5: background
    n, m = decode_normals(raw)
    assert m.tolist() == [[True, False, False, False]]
    assert (n[0, 1:] == 0).all()


def test_raw_float_normals_are_renormalised():
    raw = np.zeros((2, 2, 3), np.float32)
    raw[0, 0] = [0, 0, 1.2]
    raw[1, 1] = [np.nan, 0, 1]
    n, m = decode_normals(raw)
    assert m.tolist() == [[True, False], [False, False]]
    np.testing.assert_allclose(n[0, 0], [0, 0, 1])


def test_photographs(shared_data):
    img = load_image(str(shared_data / "images" / "astronaut.png"), False, CTX)
    assert img.shape == (512, 512, 3) and img.dtype == np.float32
    assert 0 <= img.min() and img.max() <= 1 and img.std() > 0.1
    coins = load_image(str(shared_data / "images" / "coins.png"), False, CTX)
    assert coins.shape == (303, 384, 3)
    assert np.array_equal(coins[..., 0], coins[..., 2])  # grey file -> equal channels
    grey = load_image(str(shared_data / "images" / "coffee.png"), True, CTX)
    assert grey.shape == (400, 600)


def test_silhouette_as_mask(shared_data):
    m = load_mask(str(shared_data / "images" / "horse.png"), 0.5, False, CTX)
    assert m.shape == (328, 400) and m.dtype == bool and 0.05 < m.mean() < 0.95
    inv = load_mask(str(shared_data / "images" / "horse.png"), 0.5, True, CTX)
    assert (inv == ~m).all()


def test_middlebury_disparity_tiff(shared_data):
    out = load_height(str(shared_data / "depth" / "Cones_LEFT_GT.tif"), 1.0, None, 0.0, CTX)
    h, m = out["height"], out["mask"]
    assert h.shape == (375, 450) and h.dtype == np.float32
    assert 0.5 < m.mean() < 1.0  # 0 = unknown disparity became background
    assert (h[~m] == 0).all() and h[m].min() > 0 and h.max() < 256


def test_dem_npz(shared_data):
    path = str(shared_data / "depth" / "jacksboro_fault_dem.npz")
    out = load_height(path, 0.5, "elevation", None, CTX)
    raw = np.load(path)["elevation"].astype(np.float32)
    np.testing.assert_allclose(out["height"], raw * 0.5)
    assert out["mask"].all()
    # without a key, the only 2-D array of the archive is taken (the others are scalars)
    auto = load_height(path, 0.5, None, None, CTX)
    np.testing.assert_array_equal(auto["height"], out["height"])


def test_npz_with_two_maps_needs_a_key(tmp_path):
    np.savez(tmp_path / "two.npz", a=np.zeros((3, 3)), b=np.ones((3, 3)))
    with pytest.raises(InputFileError, match="key"):
        load_height(str(tmp_path / "two.npz"), 1.0, None, None, CTX)
    with pytest.raises(InputFileError, match="no array 'c'"):
        load_height(str(tmp_path / "two.npz"), 1.0, "c", None, CTX)
    out = load_height(str(tmp_path / "two.npz"), 1.0, "b", None, CTX)
    assert (out["height"] == 1).all()


def test_diligent_depth_nan_is_background(shared_data):
    out = load_height(str(shared_data / "normals" / "diligent_bear" / "depth_gt.npz"), 1.0,
                      "depth_gt", None, CTX)
    assert 0.05 < out["mask"].mean() < 0.9
    assert np.isfinite(out["height"]).all() and (out["height"][~out["mask"]] == 0).all()


def test_height_formats_agree(tmp_path):
    z = (np.arange(12, dtype=np.float32).reshape(3, 4) - 3) * 0.25
    np.save(tmp_path / "z.npy", z)
    write_exr(tmp_path / "z.exr", {"Y": z})
    write_png(tmp_path / "z.png", np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000)
    import cv2

    cv2.imwrite(str(tmp_path / "z.tif"), z)
    for ext in ("npy", "exr", "tif"):
        out = load_height(str(tmp_path / f"z.{ext}"), 2.0, None, None, CTX)
        np.testing.assert_allclose(out["height"], 2 * z, err_msg=ext)
    png = load_height(str(tmp_path / "z.png"), 1.0, None, None, CTX)["height"]
    np.testing.assert_allclose(png, np.arange(12).reshape(3, 4) * 1000.0)


def test_labels_are_ranked(tmp_path):
    vals = np.array([[7, 7, 200], [3, 200, 3]], np.uint8)
    write_png(tmp_path / "l.png", vals)
    lab = load_labels(str(tmp_path / "l.png"), CTX)
    assert lab.tolist() == [[1, 1, 2], [0, 2, 0]]
    rgb = np.zeros((1, 3, 3), np.uint8)
    rgb[0, 1] = [255, 0, 0]
    rgb[0, 2] = [0, 0, 255]
    write_png(tmp_path / "c.png", rgb)
    assert load_labels(str(tmp_path / "c.png"), CTX).tolist() == [[0, 2, 1]]


def test_pixel_limit_refused_before_decoding(tmp_path, monkeypatch):
    write_normal_png(tmp_path / "n.png", sphere_normals(40, 40)[0])
    import cv2

    def no_decode(*a, **k):
        raise AssertionError("decoded despite the limit")

    monkeypatch.setattr(cv2, "imdecode", no_decode)
    with pytest.raises(InputFileError, match="exceeds the limit"):
        load_normals(str(tmp_path / "n.png"), None, "opengl", _ctx(max_pixels=1000))


def test_vase_mat_is_readable(shared_data):
    """The gradient data set used by the solve tests is where the loaders' tests expect it."""
    data = scipy.io.loadmat(str(shared_data / "depth" / "vase.mat"))
    assert {"p", "q", "u", "mask"} <= set(data)


MAPS = ["Fig4_reading", "Fig5_human", "Fig5_owl", "diligent_bear", "diligent_cat",
        "diligent_cow", "diligent_pot2", "diligent_reading", "supp_vase"]


def _flip_green_png(src, dst):
    """The same map saved in the other convention: G = c_max - G, as a DirectX export is."""
    import cv2

    raw = cv2.imread(str(src), cv2.IMREAD_UNCHANGED)
    raw[:, :, 1] = np.iinfo(raw.dtype).max - raw[:, :, 1]  # BGR(A): index 1 is green
    cv2.imwrite(str(dst), raw)


@pytest.mark.parametrize("name", MAPS)
def test_the_green_convention_is_told_from_the_map(shared_data, tmp_path, name):
    folder = shared_data / "normals" / name
    flipped = tmp_path / "flipped.png"
    _flip_green_png(folder / "normal_map.png", flipped)
    ctx = Context(quiet=True)
    gl = load_normals(str(folder / "normal_map.png"), str(folder / "mask.png"), "opengl", ctx)
    assert ctx.warnings == []  # read as it was made: nothing to say
    ctx = Context(quiet=True)
    wrong = load_normals(str(flipped), str(folder / "mask.png"), "opengl", ctx)
    assert len(ctx.warnings) == 1 and "directx" in ctx.warnings[0]
    ctx = Context(quiet=True)
    auto = load_normals(str(flipped), str(folder / "mask.png"), "auto", ctx)
    named = load_normals(str(flipped), str(folder / "mask.png"), "directx", ctx)
    assert ctx.warnings == []
    assert auto["normals"].tobytes() == named["normals"].tobytes()  # auto is directx here
    m = gl["mask"]
    assert (auto["mask"] == m).all() and (wrong["mask"] == m).all()
    np.testing.assert_allclose(auto["normals"], gl["normals"], atol=2e-3)  # the same map
    assert np.abs(wrong["normals"][m, 1] + gl["normals"][m, 1]).max() < 2e-3
    assert load_normals(str(folder / "normal_map.png"), str(folder / "mask.png"), "auto",
                        ctx)["normals"].tobytes() == gl["normals"].tobytes()
    assert ctx.warnings == []
    load_normals(str(folder / "normal_map.png"), str(folder / "mask.png"), "directx", ctx)
    assert len(ctx.warnings) == 1 and "the opengl convention" in ctx.warnings[0]


def test_analytic_shapes_tell_their_convention_or_nothing():
    from nodes.load import green_curls, guess_convention

    n, m = sphere_normals(96, 96)
    curls = green_curls(n, m)
    assert curls[0] < 0.1 * curls[1]  # a height field's normals curl (almost) not at all
    assert guess_convention(n, m) == "opengl"
    flipped = n * np.array([1, -1, 1], np.float32)
    assert guess_convention(flipped, m) == "directx"
    # a ridge across the picture (z a function of y alone) reads the same both ways
    y = np.linspace(-2, 2, 64)[:, None] * np.ones((1, 80))
    ridge = np.dstack([np.zeros_like(y), 2 * y, np.ones_like(y)])  # n ~ (0, -dz/dy, 1)
    ridge = (ridge / np.linalg.norm(ridge, axis=2, keepdims=True)).astype(np.float32)
    assert guess_convention(ridge, np.ones(y.shape, bool)) is None
    # too few usable cells tell nothing
    small = np.zeros((96, 96), bool)
    small[:10, :10] = m[43:53, 43:53]
    assert guess_convention(n, small) is None


def test_curls_are_summed_in_row_blocks_exactly(monkeypatch):
    import nodes.load as load

    n, m = sphere_normals(150, 90)
    whole = load.green_curls(n, m)
    monkeypatch.setattr(load, "CURL_ROWS", 7)  # blocks that overlap by one row
    np.testing.assert_allclose(load.green_curls(n, m), whole, rtol=1e-5)
    assert load.green_curls(n, m)[2] == whole[2]


def test_a_sphere_saved_with_green_down_is_told_and_read_back(tmp_path):
    """Without any shared data: a hemisphere written as a 16-bit PNG the DirectX way (G
    flipped) is warned about as opengl, and read back exactly as the right map by auto."""
    n, m = sphere_normals(80, 96)
    write_normal_png(tmp_path / "gl.png", n, bits=16)
    write_normal_png(tmp_path / "dx.png", n * np.array([1, -1, 1], np.float32), bits=16)
    ctx = Context(quiet=True)
    right = load_normals(str(tmp_path / "gl.png"), None, "opengl", ctx)
    assert ctx.warnings == []
    wrong = load_normals(str(tmp_path / "dx.png"), None, "opengl", ctx)
    assert len(ctx.warnings) == 1 and "directx convention (green down)" in ctx.warnings[0]
    ctx = Context(quiet=True)
    auto = load_normals(str(tmp_path / "dx.png"), None, "auto", ctx)
    named = load_normals(str(tmp_path / "dx.png"), None, "directx", ctx)
    assert ctx.warnings == []
    assert auto["normals"].tobytes() == named["normals"].tobytes()
    np.testing.assert_allclose(auto["normals"], right["normals"], atol=1e-4)
    assert (auto["normals"][~auto["mask"]] == 0).all()
    assert np.signbit(auto["normals"][~auto["mask"]]).sum() == 0  # background +0, as decoded
    assert np.abs(wrong["normals"][m, 1] + right["normals"][m, 1]).max() < 1e-4


def test_a_mask_of_another_size_is_refused_naming_both_sizes(tmp_path):
    n, _ = sphere_normals(16, 24)
    write_normal_png(tmp_path / "n.png", n, bits=16)
    write_png(tmp_path / "m.png", np.full((5, 7), 255, np.uint8))  # 7 wide, 5 high
    with pytest.raises(InputFileError) as e:
        load_normals(str(tmp_path / "n.png"), str(tmp_path / "m.png"), "opengl", CTX)
    assert e.value.field == "mask"
    assert "m.png: mask is 7x5 but the map is 24x16" in str(e.value)


def test_what_the_loaders_refuse_or_warn_about(tmp_path):
    np.save(tmp_path / "flat.npy", np.ones((4, 5), np.float32))
    with pytest.raises(InputFileError) as e:
        load_normals(str(tmp_path / "flat.npy"), None, "opengl", CTX)
    assert e.value.field == "path"
    assert e.value.message == "flat.npy: a normal map needs 3 channels (RGB), got 1"
    with pytest.raises(InputFileError, match="needs 3 channels \\(RGB\\), got 2"):
        decode_normals(np.zeros((2, 2, 2), np.float32))
    ctx = Context(quiet=True)
    np.save(tmp_path / "zero.npy", np.zeros((4, 5, 3), np.float32))
    out = load_normals(str(tmp_path / "zero.npy"), None, "opengl", ctx)
    assert not out["mask"].any() and ctx.warnings == ["zero.npy: no foreground pixel"]
    for arr, words in ((np.zeros((3, 3, 5)), "an image has 1 to 4 channels, got 5"),
                       (np.zeros((3, 3, 0)), "an image has 1 to 4 channels, got 0"),
                       (np.zeros((3, 3, 2, 2)), "expected a 2-D image, got shape (3, 3, 2, 2)"),
                       (np.full((3, 3), np.nan), "the image holds non-finite values")):
        np.save(tmp_path / "i.npy", arr)
        with pytest.raises(InputFileError) as e:
            load_image(str(tmp_path / "i.npy"), False, CTX)
        assert e.value.field == "path" and e.value.message == f"i.npy: {words}"
    np.save(tmp_path / "f.npy", np.array([[0.0, 1.5]]))
    with pytest.raises(InputFileError, match="holds whole numbers"):
        load_labels(str(tmp_path / "f.npy"), CTX)
    for loader in (lambda p: load_image(p, False, CTX), lambda p: load_mask(p, 0.5, False, CTX),
                   lambda p: load_labels(p, CTX)):
        with pytest.raises(InputFileError) as e:
            loader(str(tmp_path / "gone.png"))
        assert e.value.field == "path" and "file not found" in e.value.message


def test_grey_with_alpha_and_rgba_label_maps(tmp_path):
    ga = np.zeros((2, 3, 2), np.uint8)
    ga[..., 0] = [[0, 51, 255], [102, 0, 0]]
    ga[..., 1] = 255
    np.save(tmp_path / "ga.npy", ga)
    img = load_image(str(tmp_path / "ga.npy"), False, CTX)
    assert img.shape == (2, 3, 3) and (img == (ga[..., :1] / 255.0).astype(np.float32)).all()
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[0, 0] = [255, 0, 0]
    write_png(tmp_path / "c.png", rgb)
    grey = load_image(str(tmp_path / "c.png"), True, CTX)
    assert grey.shape == (2, 2) and grey[0, 0] == pytest.approx(0.299) and grey[1, 1] == 0
    rgba = np.zeros((1, 3, 4), np.uint8)
    rgba[0, 1] = [9, 9, 9, 255]
    rgba[0, 2] = [9, 9, 9, 0]  # the same colour, another alpha: the same label
    write_png(tmp_path / "l.png", rgba)
    assert load_labels(str(tmp_path / "l.png"), CTX).tolist() == [[0, 1, 1]]


def test_height_maps_of_one_channel_only_and_their_warnings(tmp_path):
    ctx = Context(quiet=True)
    np.save(tmp_path / "one.npy", np.arange(6.0).reshape(2, 3, 1))
    out = load_height(str(tmp_path / "one.npy"), 2.0, None, None, ctx)
    assert out["height"].tolist() == [[0, 2, 4], [6, 8, 10]] and out["mask"].all()
    for arr, words in ((np.zeros((2, 3, 3)), "a height map has one channel, got 3"),
                       (np.zeros((2, 3, 1, 2)), "a height map has one channel, got 4 "
                                                "dimensions")):
        np.save(tmp_path / "h.npy", arr)
        with pytest.raises(InputFileError) as e:
            load_height(str(tmp_path / "h.npy"), 1.0, None, None, ctx)
        assert e.value.field == "path" and e.value.message == f"h.npy: {words}"
    write_png(tmp_path / "h8.png", np.array([[0, 255]], np.uint8))
    assert load_height(str(tmp_path / "h8.png"), 1.0, None, None, ctx)["height"].tolist() == \
        [[0, 255]]
    np.save(tmp_path / "nan.npy", np.full((2, 2), np.nan))
    none = load_height(str(tmp_path / "nan.npy"), 1.0, None, None, ctx)
    assert not none["mask"].any() and (none["height"] == 0).all()
    assert ctx.warnings == ["h8.png: an 8-bit height map has only 256 levels (terraces); "
                            "prefer 16-bit PNG, TIFF or EXR", "nan.npy: no valid height value"]
    np.save(tmp_path / "z.npy", np.array([[0.0, 5.0], [7.0, 5.0]]))
    out = load_height(str(tmp_path / "z.npy"), 1.0, None, 5.0, ctx)
    assert out["mask"].tolist() == [[True, False], [True, False]]
    assert out["height"].tolist() == [[0, 0], [7, 0]]


def test_heights_beyond_float32_after_scaling_are_refused(tmp_path):
    np.save(tmp_path / "big.npy", np.full((2, 2), 3e38, np.float32))
    assert np.isfinite(load_height(str(tmp_path / "big.npy"), 1.0, None, None, CTX)["height"]).all()
    for scale in (10.0, -10.0):
        with pytest.raises(InputFileError) as e:
            load_height(str(tmp_path / "big.npy"), scale, None, None, CTX)
        assert e.value.field == "scale" and "heights overflow after scaling" in e.value.message
    np.save(tmp_path / "huge.npy", np.full((2, 2), 1e300))
    with pytest.raises(InputFileError, match="overflow"):
        load_height(str(tmp_path / "huge.npy"), 1e10, None, None, CTX)


@pytest.mark.parametrize("loader", ["load_normals", "load_image", "load_mask", "load_labels",
                                    "load_height"])
def test_a_loader_without_a_file_is_refused_while_planning(tmp_path, loader):
    from tests.nodes._plan import assert_refused

    assert_refused(tmp_path, f"  x: {{type: {loader}}}\n", "path")


def test_green_curls_count_every_cell_of_four_foreground_pixels_across_the_row_chunks():
    from nodes.load import CURL_ROWS, green_curls

    for h in (5, CURL_ROWS + 3):  # one chunk, then two sharing a row
        flat = np.zeros((h, 7, 3), np.float32)
        flat[..., 2] = 1.0
        mask = np.ones((h, 7), bool)
        assert green_curls(flat, mask) == (0.0, 0.0, (h - 1) * 6)
        mask[2, 3] = False  # an inner pixel: the four cells around it go
        assert green_curls(flat, mask)[2] == (h - 1) * 6 - 4
    assert green_curls(flat[:1], mask[:1]) == (0.0, 0.0, 0)  # one row: no cell
