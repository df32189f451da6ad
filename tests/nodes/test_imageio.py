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
