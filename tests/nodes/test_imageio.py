"""Round trips through every map writer, read back with the loaders or an independent reader."""

from __future__ import annotations

import json

import cv2
import numpy as np
import OpenEXR
import pytest

from graph.context import Context
from graph.registry import default_registry
from nodes.imageio import png_text, read_exr
from nodes.load import load_height, load_image, load_labels, load_mask, load_normals
from tests.helpers import sphere_normals

CTX = Context(quiet=True)
META = {"relief:key": "abc", "relief:params": json.dumps({"a": 1})}


def _write(type_name, ext, value, path):
    w = default_registry().writer_for(type_name, ext)
    assert w is not None, (type_name, ext)
    w.func(str(path), value, META)
    return path


@pytest.mark.parametrize("ext", ["png", "exr", "npy"])
def test_normals_round_trip(tmp_path, ext):
    n, m = sphere_normals(20, 30)
    p = _write("normals", ext, n, tmp_path / f"n.{ext}")
    back = load_normals(str(p), None, "opengl", CTX)
    assert (back["mask"] == m).all()
    tol = 1e-4 if ext == "png" else 1e-6
    np.testing.assert_allclose(back["normals"], n, atol=tol)


def test_normals_png_is_16_bit_with_black_background(tmp_path):
    n, m = sphere_normals(20, 30)
    p = _write("normals", "png", n, tmp_path / "n.png")
    raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (20, 30, 3)
    assert (raw[~m] == 0).all()
    assert png_text(p)["relief:key"] == "abc"


@pytest.mark.parametrize("ext", ["exr", "npy", "tif"])
def test_height_float_round_trip(tmp_path, ext):
    z = np.random.default_rng(1).normal(size=(13, 17)).astype(np.float32) * 40
    p = _write("height", ext, z, tmp_path / f"z.{ext}")
    back = load_height(str(p), 1.0, None, None, CTX)["height"]
    np.testing.assert_array_equal(back, z)


def test_height_exr_metadata_and_single_channel(tmp_path):
    z = np.ones((4, 5), np.float32)
    p = _write("height", "exr", z, tmp_path / "z.exr")
    with OpenEXR.File(str(p), header_only=True) as f:
        assert f.header()["relief:key"] == "abc"
    with OpenEXR.File(str(p), separate_channels=True) as f:
        assert list(f.channels()) == ["Y"]


def test_height_png_spans_16_bits(tmp_path):
    z = np.linspace(-2, 5, 6 * 7, dtype=np.float32).reshape(6, 7)
    p = _write("height", "png", z, tmp_path / "z.png")
    raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.min() == 0 and raw.max() == 65535
    expect = np.rint((z - z.min()) / (z.max() - z.min()) * 65535)
    np.testing.assert_array_equal(raw, expect)
    meta = png_text(p)
    assert float(meta["relief:height_min"]) == pytest.approx(-2.0)


def test_gradient_round_trip(tmp_path):
    g = np.random.default_rng(2).normal(size=(5, 6, 2)).astype(np.float32)
    p = _write("gradient", "exr", g, tmp_path / "g.exr")
    back = read_exr(p)
    np.testing.assert_array_equal(back[..., 0], g[..., 0])
    with OpenEXR.File(str(p), separate_channels=True) as f:
        np.testing.assert_array_equal(f.channels()["Y"].pixels, g[..., 1])
    p = _write("gradient", "npy", g, tmp_path / "g.npy")
    np.testing.assert_array_equal(np.load(p), g)


def test_mask_and_labels_round_trip(tmp_path):
    m = np.random.default_rng(3).random((9, 11)) > 0.5
    for ext in ("png", "npy"):
        p = _write("mask", ext, m, tmp_path / f"m.{ext}")
        assert (load_mask(str(p), 0.5, False, CTX) == m).all()  # our own masks read back
        if ext == "npy":
            assert (np.load(p) == m).all()
    lab = np.random.default_rng(4).integers(0, 300, size=(9, 11)).astype(np.int32)
    p = _write("labels", "png", lab, tmp_path / "l.png")
    raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and (raw == lab).all()
    relabeled = load_labels(str(p), CTX)
    assert (np.argsort(np.unique(lab)) == np.unique(relabeled)).all()


@pytest.mark.parametrize("ext,tol", [("png", 0.5 / 255 + 1e-6), ("jpg", 0.08), ("exr", 0),
                                     ("npy", 0)])
def test_image_round_trip(tmp_path, ext, tol):
    yy, xx = np.mgrid[0:16, 0:24] / 24.0
    img = np.stack([xx, yy, 0.5 * np.ones_like(xx)], -1).astype(np.float32)
    p = _write("image", ext, img, tmp_path / f"i.{ext}")
    back = np.load(p) if ext == "npy" else load_image(str(p), False, CTX)
    assert np.abs(back - img).max() <= tol


def test_writers_are_deterministic(tmp_path):
    n, _ = sphere_normals(20, 30)
    a = _write("normals", "png", n, tmp_path / "a.png").read_bytes()
    b = _write("normals", "png", n, tmp_path / "b.png").read_bytes()
    assert a == b
    a = _write("height", "exr", n[..., 2], tmp_path / "a.exr").read_bytes()
    b = _write("height", "exr", n[..., 2], tmp_path / "b.exr").read_bytes()
    assert a == b


def test_every_spec_extension_has_a_writer():
    reg = default_registry()
    spec = {"normals": ["png", "exr", "npy"], "height": ["exr", "npy", "png", "tif"],
            "gradient": ["exr", "npy"], "mask": ["png", "npy"], "labels": ["png", "npy"],
            "image": ["png", "jpg", "exr", "npy"], "mesh": ["stl", "obj", "ply", "3mf", "glb"]}
    for t, exts in spec.items():
        for e in exts:
            assert reg.writer_for(t, e) is not None, (t, e)


@pytest.mark.parametrize("ext", [".npy", ".npz", ".exr", ".png", ".tif"])
def test_probing_a_missing_file_says_it_is_not_found(tmp_path, ext):
    from graph.errors import InputFileError
    from nodes.imageio import probe_shape

    with pytest.raises(InputFileError) as e:
        probe_shape(tmp_path / f"gone{ext}")
    assert "file not found" in str(e.value) and f"gone{ext}" in str(e.value)


@pytest.mark.parametrize("ext", [".npy", ".png"])
def test_a_link_to_a_missing_file_says_it_is_not_found(tmp_path, ext):
    """A dangling symbolic link exists as a name, but opening it finds nothing."""
    from graph.errors import InputFileError
    from nodes.imageio import probe_shape

    link = tmp_path / f"link{ext}"
    link.symlink_to(tmp_path / f"gone{ext}")
    with pytest.raises(InputFileError) as e:
        probe_shape(link)
    assert str(e.value) == f"link{ext}: file not found"


def _refused(path, words, read=None):
    from graph.errors import InputFileError
    from nodes.imageio import read_raster

    with pytest.raises(InputFileError) as e:
        (read or (lambda p: read_raster(p, 10 ** 9)))(path)
    assert str(e.value).startswith(f"{path.name}: ") and words in str(e.value), str(e.value)


def test_files_that_are_no_map_are_refused_by_name(tmp_path):
    from nodes.imageio import read_exr, read_npy, read_npz, write_png

    np.save(tmp_path / "line.npy", np.arange(5.0))
    _refused(tmp_path / "line.npy", "expected a 2-D map, got an array of shape (5,)")
    np.save(tmp_path / "empty.npy", np.zeros((0, 3)))
    _refused(tmp_path / "empty.npy", "the array is empty (shape (0, 3))")
    np.save(tmp_path / "complex.npy", np.ones((2, 2), complex))
    _refused(tmp_path / "complex.npy", "expected a numeric array, got dtype complex128")
    np.save(tmp_path / "objects.npy", np.array([[None, 1]], dtype=object), allow_pickle=True)
    _refused(tmp_path / "objects.npy", "not a plain numeric array (", read_npy)
    _refused(tmp_path / "gone.npy", "not a readable NPY file (", read_npy)
    (tmp_path / "junk.png").write_bytes(b"not a picture at all")
    _refused(tmp_path / "junk.png", "not a readable .png file (")
    np.savez(tmp_path / "two.npz", a=np.zeros((2, 2)), b=np.ones((3, 3)))
    _refused(tmp_path / "two.npz", "an NPZ archive holds several arrays; use load_height")
    (tmp_path / "junk.npz").write_bytes(b"PK not a zip")
    _refused(tmp_path / "junk.npz", "not a readable NPZ file (", lambda p: read_npz(p, None))
    (tmp_path / "junk.exr").write_bytes(b"v/1\x01 not an exr")
    _refused(tmp_path / "junk.exr", "not a readable EXR file (", read_exr)
    from PIL import Image

    Image.fromarray(np.zeros((3, 4), np.uint8)).save(tmp_path / "a.gif")
    _refused(tmp_path / "a.gif", "unsupported file type '.gif'")
    write_png(tmp_path / "cut.png", np.zeros((8, 8), np.uint8))
    data = (tmp_path / "cut.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[:-6])
    _refused(tmp_path / "cut.png", "the file is truncated")
    cv2.imwrite(str(tmp_path / "cut.jpg"), np.zeros((8, 8), np.uint8))
    data = (tmp_path / "cut.jpg").read_bytes()
    assert data.endswith(b"\xff\xd9")
    (tmp_path / "cut.jpg").write_bytes(data[:-2])
    _refused(tmp_path / "cut.jpg", "the file is truncated")
    (tmp_path / "bad.png").write_bytes((tmp_path / "cut.png").read_bytes()[:33]  # its header
                                       + b"\x00\x00\x00\x04IDATjunk\x00\x00\x00\x00"
                                       + b"\x00\x00\x00\x00IEND\xaeB`\x82")
    _refused(tmp_path / "bad.png", "not a readable .png image (")


def test_the_decoders_own_pixel_ceiling_is_said_whatever_the_limit(tmp_path, monkeypatch):
    import nodes.imageio as imageio

    imageio.write_png(tmp_path / "p.png", np.zeros((4, 5), np.uint8))
    monkeypatch.setattr(imageio, "OPENCV_MAX_PIXELS", 19)
    _refused(tmp_path / "p.png", "5 x 4 = 20 pixels is more than the image decoder accepts "
             "(19, whatever --max-pixels says)")
    monkeypatch.setattr(imageio, "OPENCV_MAX_PIXELS", 20)
    assert imageio.read_raster(tmp_path / "p.png", 20).shape == (4, 5)
    _refused(tmp_path / "p.png", "5 x 4 = 20 pixels exceeds the limit of 19 (raise it with "
             "--max-pixels)", lambda p: imageio.read_raster(p, 19))


def test_grey_scale_and_channel_order():
    from nodes.imageio import encode_png, full_scale, grey, to_unit

    rgb = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255]]], np.uint8)
    np.testing.assert_allclose(grey(rgb), [[0.299 * 255, 0.587 * 255, 0.114 * 255]], rtol=1e-6)
    assert grey(rgb).dtype == np.float32
    two = np.dstack([np.full((2, 2), 7.0), np.full((2, 2), 9.0)])
    assert (grey(two) == 7.0).all() and (grey(two[:, :, :1]) == 7.0).all()
    g = grey(rgb.astype(np.float64), np.float32)
    assert g.dtype == np.float32 and g.flags.c_contiguous
    assert grey(np.ones((2, 3)), np.float32).dtype == np.float32
    assert full_scale(np.zeros(1, bool)) == 1.0 and full_scale(np.zeros(1, np.uint16)) == 65535
    assert full_scale(np.zeros(1, np.float32)) is None
    assert to_unit(np.array([True, False])).tolist() == [1.0, 0.0]
    import io

    from PIL import Image

    rgba = np.array([[[10, 20, 30, 40], [50, 60, 70, 0]]], np.uint8)
    back = np.asarray(Image.open(io.BytesIO(encode_png(rgba))))
    assert (back == rgba).all()
    # the compression level changes the bytes, never the picture
    y, x = np.mgrid[0:64, 0:96]
    smooth = np.dstack([(x * 2) % 256, (y * 3) % 256, (x + y) % 256]).astype(np.uint8)
    fast, small = encode_png(smooth, level=1), encode_png(smooth, level=9)
    assert len(small) < len(fast)
    for data in (fast, small):
        assert (np.asarray(Image.open(io.BytesIO(data))) == smooth).all()


def test_exception_text_is_cut_to_its_first_line():
    from nodes.imageio import _short

    assert _short(ValueError("  first\nsecond")) == "first"
    assert _short(ValueError("x" * 200)) == "x" * 160
    assert _short(KeyError()) == "KeyError"


def test_labels_out_of_png_range_and_grey_images_in_exr(tmp_path):
    with pytest.raises(ValueError, match="outside 0..65535"):
        _write("labels", "png", np.array([[-1, 2]], np.int32), tmp_path / "l.png")
    with pytest.raises(ValueError, match="outside 0..65535"):
        _write("labels", "png", np.array([[65536]], np.int32), tmp_path / "l.png")
    p = _write("labels", "png", np.array([[0, 255]], np.int32), tmp_path / "l8.png")
    assert cv2.imread(str(p), cv2.IMREAD_UNCHANGED).dtype == np.uint8
    img = np.linspace(0, 1, 12, dtype=np.float32).reshape(3, 4)
    p = _write("image", "exr", img, tmp_path / "g.exr")
    with OpenEXR.File(str(p), separate_channels=True) as f:
        assert list(f.channels()) == ["Y"]
    np.testing.assert_array_equal(read_exr(p), img)


def test_a_huge_picture_is_measured_from_its_header_not_refused_as_a_bomb(tmp_path):
    """Pillow refuses headers of more than about 179 million pixels by itself: the project
    applies its own limit, with its own message."""
    import struct
    import zlib

    from nodes.imageio import check_pixels, probe_shape

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    (tmp_path / "huge.png").write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 20000, 15000, 8, 0, 0, 0, 0))
        + chunk(b"IEND", b""))
    assert probe_shape(tmp_path / "huge.png") == (15000, 20000)
    _refused(tmp_path / "huge.png", "20000 x 15000 = 300000000 pixels exceeds the limit of "
             "1000000", lambda p: check_pixels(p, 1_000_000))
