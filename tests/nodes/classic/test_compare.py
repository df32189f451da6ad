"""caption, tile_images and join_tables: the pieces of the comparison sheet and table."""

from __future__ import annotations

import numpy as np
import pytest

from graph.errors import InputDataError
from graph.types import Table
from nodes.classic.compare import captioned, tiled
from nodes.classic.metrics import join_tables_node


def test_caption_adds_a_band_with_text():
    img = np.full((60, 80), 0.5, np.float32)
    out = captioned(img, "weyrich\na 4, tau 5")
    assert out.shape[1] == 80 and out.shape[0] > 60 and out.shape[2] == 3
    np.testing.assert_array_equal(out[:60], 0.5)
    band = out[60:]
    assert band.max() > 0.9 and (band > 0.5).mean() < 0.5  # white strokes on black
    # two lines use two text rows
    rows_with_ink = np.nonzero((band > 0.5).any(axis=(1, 2)))[0]
    assert rows_with_ink.max() - rows_with_ink.min() > band.shape[0] // 3


def test_tiles_in_rows():
    a = np.zeros((10, 12), np.float32)
    b = np.ones((8, 12, 3), np.float32)
    out = tiled([a, b, a], columns=2, gap=2)
    assert out.shape == (2 * 10 + 3 * 2, 2 * 12 + 3 * 2, 3)
    np.testing.assert_array_equal(out[2 + 1:2 + 9, 2 + 12 + 2:2 + 24 + 2], 1.0)  # b centred
    assert tiled([a] * 9).shape[1] == 3 * 12 + 4 * 4  # about the square root


def test_join_tables():
    t1 = Table(("m", "x"), (("a", 1.0),))
    t2 = Table(("m", "x"), (("b", 2.0),))
    got = join_tables_node(ctx=None, a=t1, c=t2)
    assert got.rows == (("a", 1.0), ("b", 2.0))
    with pytest.raises(InputDataError):
        join_tables_node(ctx=None, a=t1, b=Table(("m",), (("c",),)))


def test_one_column_stacks_the_images_and_too_many_columns_make_one_row():
    a = np.zeros((10, 12), np.float32)
    assert tiled([a] * 4, columns=1, gap=2).shape == (4 * 10 + 5 * 2, 12 + 2 * 2, 3)
    assert tiled([a] * 3, columns=7, gap=2).shape == (10 + 2 * 2, 3 * 12 + 4 * 2, 3)


def _ink_rows(a):
    return np.nonzero((a > 0.5).any(axis=(1, 2)))[0]


@pytest.mark.parametrize("H,W,line", [(60, 80, 12), (200, 150, 16), (1000, 120, 40)])
def test_caption_lines_have_rows_of_their_own(H, W, line):
    """One text row per line of the caption, a twelfth of the picture's height (12 to 40 px),
    at most six; each line is written across the middle of its own row, white on black, in
    [0, 1]."""
    img = np.zeros((H, W), np.float32)
    for n in (1, 3, 6, 8):
        out = captioned(img, "\n".join(["WH"] * n))
        assert out.dtype == np.float32 and out.shape == (H + min(n, 6) * line + 4, W, 3)
        assert out.min() >= 0.0 and 0.5 < out.max() <= 1.0
    for k in range(3):
        band = captioned(img, "\n" * k + "WH")[H:]
        rows = _ink_rows(band)
        assert len(rows) >= 4
        assert 2 + k * line <= rows.min() and rows.max() < 2 + (k + 1) * line
        # capitals, with no descender: about centred in the row
        assert abs((rows.min() + rows.max() + 1) / 2 - (2 + (k + 0.5) * line)) <= line / 8


def test_a_long_caption_line_is_made_smaller_until_it_fits_the_width():
    img = np.zeros((120, 90), np.float32)
    short = captioned(img, "ab")[120:]
    long = captioned(img, "a caption line far too long for it")[120:]
    for band in (short, long):
        cols = np.nonzero((band > 0.5).any(axis=(0, 2)))[0]
        assert 2 <= cols.min() and cols.max() <= 90 - 3
    assert _ink_rows(long).size < _ink_rows(short).size  # smaller letters
    assert captioned(img, "caf\u00e9").shape == captioned(img, "cafe").shape  # not ascii: "?"


def test_the_caption_and_tile_nodes():
    from graph.errors import ParamError
    from nodes.classic.compare import caption_node, tile_images_node

    img = np.full((30, 40), 0.25, np.float32)
    np.testing.assert_array_equal(caption_node.spec.call(image=img, text="a b"),
                                  captioned(img, "a b"))
    wide = np.zeros((40, 4000), np.float32)  # wide enough to show all 400 characters
    long = "x" * 399 + "W"
    got = caption_node.spec.call(image=wide, text=long + "yyyy")
    np.testing.assert_array_equal(got, captioned(wide, long))  # at most 400 characters
    assert not np.array_equal(got, captioned(wide, long[:-1]))
    a, b = np.zeros((10, 12), np.float32), np.ones((8, 9, 3), np.float32)
    got = tile_images_node.spec.call(a=a, c=b, e=a, columns=2, gap=3)
    np.testing.assert_array_equal(got, tiled([a, b, a], 2, 3))  # in port order, gaps skipped
    np.testing.assert_array_equal(tile_images_node.spec.call(l=b, b=a), tiled([a, b], 0, 4))
    with pytest.raises(ParamError) as e:
        tile_images_node.spec.check({}, set())
    assert e.value.field == "in"
    tile_images_node.spec.check({}, {"a"})
