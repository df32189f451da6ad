"""Contact sheet: layout, the look of each port type, labels."""

from __future__ import annotations

import numpy as np

from nodes.mesh import build_solid
from nodes.sheet import contact_sheet, thumbnail_rgb


def _cell(img, k, cols, thumb, rows=None):
    gap = max(2, thumb // 32)
    rows = rows or 1
    band = (img.shape[0] - (rows + 1) * gap) // rows - thumb
    r, c = divmod(k, cols)
    y, x = gap + r * (thumb + band + gap), gap + c * (thumb + gap)
    return img[y:y + thumb, x:x + thumb], img[y + thumb:y + thumb + band, x:x + thumb]


def _normals(h=40, w=40):
    n = np.zeros((h, w, 3), np.float32)
    n[10:30, 10:30] = (0.0, 0.0, 1.0)
    n[10:30, 30:] = (0.6, 0.0, 0.8)
    return n


def test_layout_and_dtype():
    items = [(f"m{k}", "mask", np.eye(20, dtype=bool)) for k in range(5)]
    img = contact_sheet(items, columns=2, thumb=64)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    gap = 2
    assert img.shape[1] == 2 * 64 + 3 * gap
    band = (img.shape[0] - 4 * gap) / 3 - 64
    assert band == int(band) and 10 < band < 64  # three rows of thumbnail + label band
    assert contact_sheet(items, thumb=64).shape[1] == 3 * 64 + 4 * gap  # ceil(sqrt(5)) = 3


def test_normals_are_rgb_with_black_background():
    rgb = thumbnail_rgb("normals", _normals())
    assert tuple(rgb[0, 0]) == (0, 0, 0)
    assert tuple(rgb[20, 20]) == (128, 128, 255)
    np.testing.assert_array_equal(rgb[20, 35], [204, 128, 230])
    img = contact_sheet([("n", "normals", _normals())], thumb=40)
    cell, _ = _cell(img, 0, 1, 40)
    assert tuple(cell[20, 20]) == (128, 128, 255) and tuple(cell[2, 2]) == (0, 0, 0)


def test_each_type_is_drawn_and_labelled():
    h, w = 30, 50
    rows, cols = np.mgrid[0:h, 0:w]
    z = np.exp(-((cols - 25) ** 2 + (rows - 15) ** 2) / 50.0).astype(np.float32) * 10
    items = [
        ("src.normals", "normals", _normals(h, w)),
        ("relief", "height", z),
        ("grad", "gradient", np.dstack([np.gradient(z, axis=1), -np.gradient(z, axis=0)])),
        ("src.mask", "mask", z > 2),
        ("labels", "labels", (cols // 17).astype(np.int32)),
        ("img", "image", np.full((h, w), 0.25, np.float32)),
        ("solid", "mesh", build_solid(z, width_mm=50.0)),
        ("what", "unknown_type", 3),
    ]
    img = contact_sheet(items, columns=4, thumb=96)
    assert img.shape[1] == 4 * 96 + 5 * 3  # the unknown item is skipped: 7 cells, 2 rows
    for k in range(7):
        cell, band = _cell(img, k, 4, 96, rows=2)
        assert cell.std() > 0 or k == 5, items[k][0]
        assert band.max() > 150  # label text drawn in white
    mask_cell, _ = _cell(img, 3, 4, 96, rows=2)
    assert (mask_cell == 255).all(axis=2).any()
    img_cell, _ = _cell(img, 5, 4, 96, rows=2)
    assert tuple(img_cell[48, 48]) == (64, 64, 64)  # images as they are
    lab_cell, _ = _cell(img, 4, 4, 96, rows=2)
    assert len({tuple(p) for p in lab_cell[48, ::10]}) >= 3  # labels get distinct colours


def test_labels_change_the_picture():
    m = np.ones((20, 20), bool)
    a = contact_sheet([("alpha", "mask", m)], thumb=64)
    b = contact_sheet([("omega", "mask", m)], thumb=64)
    assert a.shape == b.shape and not np.array_equal(a, b)
    assert np.array_equal(a[:64 + 2], b[:64 + 2])  # only the label band differs


def test_empty_and_odd_values():
    assert contact_sheet([]).dtype == np.uint8
    z = np.full((8, 8), np.nan, np.float32)
    img = contact_sheet([("nan", "height", z), ("flat", "height", np.zeros((8, 8), np.float32))],
                        thumb=32)
    assert img.ndim == 3
