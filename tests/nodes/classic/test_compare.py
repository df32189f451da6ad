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
