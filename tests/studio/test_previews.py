"""The studio's pictures and 3D answers (studio/previews.py), checked without a server: each
port type's picture against its rule (docs/studio.md), the subsampling of large pictures, the
PNG, and the relief solid, GLB facts and heights in mm against the mesh node and the writers."""

from __future__ import annotations

import colorsys
import io
import warnings

import numpy as np
import pytest
from PIL import Image

from graph.types import Mesh
from studio import previews
from studio.previews import BACKGROUND, picture

BG = [BACKGROUND] * 3


def _cube(size=(2.0, 3.0, 4.0)) -> Mesh:
    """A closed box, triangles counter-clockwise seen from outside."""
    sx, sy, sz = size
    v = np.array([[x, y, z] for x in (0, sx) for y in (0, sy) for z in (0, sz)], np.float64)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return Mesh(v, np.array(faces, np.int64))


# -- pictures --------------------------------------------------------------------------------
def test_the_background_is_the_grey_the_page_shows_for_no_value():
    import re

    from studio.server import STATIC

    js = (STATIC / "measure.js").read_text()
    grey = re.search(r"Number\.isFinite\(x\) \?.*: \[(\d+), (\d+), (\d+)\];", js)
    assert grey and [int(c) for c in grey.groups()] == BG


def test_normals_picture_is_half_plus_half_n_on_a_dark_background():
    n = np.array([[[0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, -1, 0]],
                  [[0, 0, 0], [0.4, 0, 0], [0.5, 0, 0], [0.6, 0, 0]]], np.float32)
    rgb = picture("normals", n)
    assert rgb.dtype == np.uint8 and rgb.shape == (2, 4, 3)
    # c = round((n + 1) / 2 * 255): -1 -> 0, 0 -> 128, 1 -> 255
    assert rgb[0].tolist() == [[128, 128, 255], [255, 128, 128], [0, 128, 128], [128, 0, 128]]
    # background: a vector shorter than 0.5 (|n|^2 <= 0.25), shown dark grey
    assert rgb[1, :3].tolist() == [BG, BG, BG]
    assert rgb[1, 3].tolist() == [round((0.6 + 1) * 127.5), 128, 128]


def test_grey_pictures_round_and_clip_to_8_bits():
    v = np.array([[0.0, 0.5, 1.0, 0.2], [np.nan, -1.0, 2.0, 0.999]], np.float32)
    want = [[0, 128, 255, 51], [0, 0, 255, 255]]  # round(v * 255), NaN shown as 0
    rgb = picture("image", v)
    assert rgb.shape == (2, 4, 3) and rgb.dtype == np.uint8
    assert (rgb[..., 0] == rgb[..., 1]).all() and (rgb[..., 1] == rgb[..., 2]).all()
    assert rgb[..., 0].tolist() == want
    m = np.array([[True, False], [False, True]])
    assert picture("mask", m)[..., 0].tolist() == [[255, 0], [0, 255]]
    assert (picture("mask", m) == picture("mask", m)[..., :1]).all()


def test_colour_image_is_shown_as_it_is_rounded_and_clipped():
    img = np.array([[[0.0, 0.5, 1.0], [0.2, np.nan, 1.5]],
                    [[-0.2, 0.999, 0.001], [0.25, 0.75, 0.1]]], np.float32)
    rgb = picture("image", img)
    assert rgb.dtype == np.uint8 and rgb.shape == (2, 2, 3)
    assert rgb.tolist() == [[[0, 128, 255], [51, 0, 255]], [[0, 255, 0], [64, 191, 26]]]


def test_labels_get_one_colour_each_and_label_zero_the_background():
    labels = np.array([[0, 1, 2, 3], [3, -1, 1, 0]], np.int32)
    rgb = picture("labels", labels)
    assert rgb.dtype == np.uint8 and rgb.shape == (2, 4, 3)
    assert rgb[0, 0].tolist() == BG and rgb[1, 3].tolist() == BG
    assert rgb[1, 1].tolist() == BG  # a negative label is shown as label 0
    assert (rgb[0, 1] == rgb[1, 2]).all() and (rgb[0, 3] == rgb[1, 0]).all()
    # label i: full saturation and value at hue i * golden ratio (mod 1), in 40..240
    for i, (r, c) in ((1, (0, 1)), (2, (0, 2)), (3, (0, 3))):
        hue = (i * (np.sqrt(5) - 1) / 2) % 1.0
        want = np.floor(np.array(colorsys.hsv_to_rgb(hue, 1.0, 1.0)) * 200 + 40)
        assert rgb[r, c].tolist() == want.tolist(), i
    colours = {tuple(rgb[0, c]) for c in range(4)}
    assert len(colours) == 4
    # a map of background only, and an empty one
    assert picture("labels", np.zeros((2, 3), np.int32)).tolist() == [[BG] * 3] * 2
    assert picture("labels", np.zeros((0, 3), np.int32)).shape == (0, 3, 3)


def test_gradient_picture_is_the_magnitude_over_its_99th_percentile():
    g = np.zeros((10, 20, 2), np.float32)
    g[:, :12] = (3.0, 4.0)  # magnitude 5 on most pixels: the 99th percentile
    g[0, 15] = (np.nan, 3.0)  # a missing component counts as 0
    g[1, 15] = (1.0, 0.0)
    rgb = picture("gradient", g)
    assert rgb.shape == (10, 20, 3) and (rgb[..., 0] == rgb[..., 2]).all()
    assert (rgb[:, :12, 0] == 255).all() and rgb[5, 16, 0] == 0
    assert rgb[0, 15, 0] == round(3 / 5 * 255) and rgb[1, 15, 0] == round(1 / 5 * 255)
    # every value ten times larger: the same picture
    assert (picture("gradient", g * 10) == rgb).all()


def test_a_flat_or_empty_gradient_is_black_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert (picture("gradient", np.zeros((4, 5, 2), np.float32)) == 0).all()
        assert picture("gradient", np.zeros((0, 5, 2), np.float32)).shape == (0, 5, 3)


def test_height_picture_is_lambert_shading_with_a_movable_light():
    yy, xx = np.mgrid[0:12, 0:16].astype(np.float32)
    ramp = 0.5 * xx  # dz/dx = 0.5, dz/dy = 0: n = (-0.5, 0, 1) / |.|
    n = np.array([-0.5, 0.0, 1.0]) / np.sqrt(1.25)
    for az, el in ((315.0, 45.0), (90.0, 30.0), (270.0, 60.0)):
        a, e = np.deg2rad(az), np.deg2rad(el)  # azimuth clockwise from +y (up)
        light = np.array([np.cos(e) * np.sin(a), np.cos(e) * np.cos(a), np.sin(e)])
        want = round(max(0.0, float(n @ light)) * 255)
        rgb = picture("height", ramp, azimuth=az, elevation=el)
        assert rgb.shape == (12, 16, 3) and (rgb[..., 0] == rgb[..., 2]).all()
        assert np.abs(rgb[2:-2, 2:-2].astype(int) - want).max() <= 1, (az, el)
    # a hole in the field is the background colour
    h = ramp.copy()
    h[3, 4] = np.nan
    rgb = picture("height", h)
    assert rgb[3, 4].tolist() == BG and rgb[6, 8].tolist() != BG


def test_large_pictures_are_every_kth_pixel_of_the_full_one():
    rng = np.random.default_rng(5)
    img = rng.random((50, 100)).astype(np.float32)
    full = picture("image", img)
    small = picture("image", img, longest=30)  # 100 / 30 -> every 4th pixel
    assert small.shape == (13, 25, 3) and (small == full[::4, ::4]).all()
    assert (picture("image", img, longest=50) == full[::2, ::2]).all()
    assert (picture("image", img, longest=100) == full).all()  # fits: as it is
    tiny = np.full((2, 2, 3), 0.5, np.float32)  # the sides count, not the channels
    assert picture("image", tiny, longest=2).shape == (2, 2, 3)
    assert picture("image", tiny, longest=1).shape == (1, 1, 3)
    n = np.zeros((50, 100, 3), np.float32)
    n[..., 2] = 1
    n[:, ::3] = 0
    assert (picture("normals", n, longest=49) == picture("normals", n)[::3, ::3]).all()
    # a height is shaded at full size, then subsampled (its slopes are the full field's)
    yy, xx = np.mgrid[0:40, 0:60].astype(np.float32)
    h = np.sin(xx / 3.0) * 4 + yy * 0.2
    assert (picture("height", h, longest=20) == picture("height", h)[::3, ::3]).all()
    m = rng.random((40, 60)) > 0.5
    assert (picture("mask", m, longest=15) == picture("mask", m)[::4, ::4]).all()
    g = rng.normal(size=(40, 60, 2)).astype(np.float32)
    assert picture("gradient", g, longest=30).shape == (20, 30, 3)


def test_an_unknown_type_is_refused_by_name():
    with pytest.raises(ValueError, match="no preview for type 'table'"):
        picture("table", np.zeros((2, 2)))


def test_a_mesh_is_rendered_and_lit_with_a_floor_of_light():
    from nodes.render_mesh import render_mesh
    from nodes.shade import light_direction

    mesh = _cube()
    rgb = picture("mesh", mesh, longest=64)
    r = render_mesh(mesh.vertices, mesh.faces, size=64, up="y", pitch=-35.0, margin=0.05)
    assert rgb.shape == r.mask.shape + (3,) and rgb.dtype == np.uint8
    assert (rgb[~r.mask] == BACKGROUND).all() and r.mask.any() and (~r.mask).any()
    lit = np.clip(r.normals[r.mask] @ light_direction(315.0, 45.0), 0, 1)
    want = np.rint((0.15 + 0.85 * lit) * 255)
    assert np.abs(rgb[r.mask][:, 0] - want).max() <= 1
    assert rgb[r.mask].min() >= round(0.15 * 255)  # faces turned away are not black
    # a Mesh value is drawn as a mesh whatever the port type says; the light moves
    assert (picture("height", mesh, longest=64) == rgb).all()
    assert (picture("mesh", mesh, longest=64, azimuth=135.0) != rgb).any()
    assert picture("mesh", mesh, longest=5000).shape[1] == 1024  # at most 1024 px wide


def test_png_reads_back_as_the_picture():
    rgb = np.random.default_rng(0).integers(0, 256, (7, 9, 3), dtype=np.uint8)
    for arr in (rgb, rgb[:, ::2], rgb[::-1]):  # a view that is not contiguous too
        data = previews.preview_png(arr)
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert (np.asarray(Image.open(io.BytesIO(data))) == arr).all()


def test_a_grey_png_is_one_channel_and_the_same_picture():
    rng = np.random.default_rng(1)
    grey = np.repeat(rng.integers(0, 256, (7, 9, 1), dtype=np.uint8), 3, axis=2)
    for arr, mode in ((grey, "L"), (grey[:, ::-2], "L")):
        img = Image.open(io.BytesIO(previews.preview_png(arr)))
        assert img.mode == mode and (np.asarray(img.convert("RGB")) == arr).all()
    for k in range(3):  # one channel off by one in one pixel: a colour picture
        near = grey.copy()
        near[3, 4, k] ^= 1
        img = Image.open(io.BytesIO(previews.preview_png(near)))
        assert img.mode == "RGB" and (np.asarray(img) == near).all()


# -- the 3D view -----------------------------------------------------------------------------
def test_display_step_keeps_at_most_display_samples_a_side():
    n = previews.DISPLAY_SAMPLES
    assert previews.display_step((n, 10)) == 1 and previews.display_step((10, n)) == 1
    assert previews.display_step((n + 1, 10)) == 2 and previews.display_step((10, 2 * n)) == 2
    assert previews.display_step((3, 2 * n + 1, 3)) == 3
    assert previews.display_step((0, 0)) == 1
    for side in (300, 511, 512, 513, 1000, 4096):
        k = previews.display_step((side, 7))
        assert len(range(0, side, k)) <= n < len(range(0, side, k - 1)) or k == 1


def _mesh_params(**over):
    from graph.registry import default_registry

    spec = default_registry().get(previews.MESH_NODE)
    return {**{d.name: d.default for d in spec.params}, "width_mm": 30.0, **over}


def _height(h=24, w=30):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    z = np.exp(-((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / 40.0) * 6.0 + 0.1 * xx
    return z - z.min()  # lowest sample 0: the plate's top


def test_relief_solid_is_the_mesh_nodes_solid_and_its_display_copy_a_coarser_grid():
    from nodes.mesh.node import relief_mesh

    h = _height()
    mask = np.zeros(h.shape, bool)
    mask[3:20, 4:26] = True
    params = _mesh_params(simplify_mm=0.05, crop="mask")
    before = dict(params)
    exact = previews.relief_solid(h, mask, params)
    want = relief_mesh(h, mask, **params)
    assert (exact.vertices == want.vertices).all() and (exact.faces == want.faces).all()
    copy = previews.relief_solid(h, mask, params, step=2)
    coarse = relief_mesh(np.ascontiguousarray(h[::2, ::2]), np.ascontiguousarray(mask[::2, ::2]),
                         **{**params, "simplify_mm": 0.0})
    assert (copy.vertices == coarse.vertices).all() and (copy.faces == coarse.faces).all()
    assert params == before  # the caller's params are left as they were
    plain = previews.relief_solid(h, None, _mesh_params(), step=3)
    grid = relief_mesh(np.ascontiguousarray(h[::3, ::3]), None, **_mesh_params())
    assert (plain.vertices == grid.vertices).all() and len(plain.faces) == len(grid.faces)


def test_glb_answer_gives_the_writers_bytes_and_the_facts():
    from nodes.mesh_io import glb_bytes, stl_bytes

    cube = _cube((2.0, 3.0, 4.5))
    data, facts = previews.glb_answer(cube)
    assert data == glb_bytes(cube)
    assert facts["X-Relief-Triangles"] == "12" and facts["X-Relief-Watertight"] == "yes"
    assert facts["X-Relief-STL-Bytes"] == str(len(stl_bytes(cube)))
    assert facts["X-Relief-Extent-mm"] == "2 3 4.5"
    # a solid known to be one (a mesh node's) is not checked again: the same answer
    assert previews.glb_answer(cube, checked=True) == (data, facts)
    # an open surface: watertight says why not, on one ASCII line
    half = Mesh(cube.vertices, cube.faces[:10])
    _, facts = previews.glb_answer(half)
    why = facts["X-Relief-Watertight"]
    assert why.startswith("no: ") and "watertight" in why and why.isascii() and "\n" not in why
    assert facts["X-Relief-Triangles"] == "10" and facts["X-Relief-STL-Bytes"] == str(
        len(stl_bytes(half)))


def test_header_text_is_one_ascii_line_of_at_most_300_characters():
    assert previews._ascii("a\n  b\t\u00b5c ") == "a b ?c"
    long = previews._ascii("x" * 400)
    assert long == "x" * 300


def test_height_mm_maps_like_the_mesh_node_or_says_none():
    h = _height()
    p = _mesh_params(width_mm=30.0, depth_mm=4.0, base_mm=1.5)
    zmm, px = previews.height_mm(h, None, p)
    assert zmm.dtype == np.float32 and zmm.shape == h.shape and px == pytest.approx(30.0 / 30)
    assert zmm.min() == pytest.approx(1.5) and zmm.max() == pytest.approx(5.5, abs=1e-5)
    i = np.unravel_index(np.argmax(h), h.shape)
    assert zmm[i] == pytest.approx(5.5, abs=1e-5)
    # cut along a mask: no top outside it
    mask = np.zeros(h.shape, bool)
    mask[5:15, 5:20] = True
    zmm, px = previews.height_mm(h, mask, {**p, "crop": "mask"})
    assert np.isnan(zmm[~mask]).all() and np.isfinite(zmm[mask]).all()
    assert np.nanmax(zmm) == pytest.approx(5.5, abs=1e-5) and px == pytest.approx(1.0)
    # on the plate, the mask is ground only: every sample has a top
    zmm, _ = previews.height_mm(h, mask, p)
    assert np.isfinite(zmm).all()
    for other in ({"style": "sunken"}, {"crop": "fit"}, {"margin_mm": 2.0}, {"rim_mm": 1.0}):
        assert previews.height_mm(h, None, {**p, **other}) is None, other
