"""Contact sheet: layout, the look of each port type, labels."""

from __future__ import annotations

import numpy as np

from nodes.mesh import build_solid
from nodes.sheet import contact_sheet, contact_table, thumbnail_rgb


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


# ------------------------------------------------------------------------- the look of each type

def _lit_rows_cols(img, thresh=60):
    ys, xs = np.nonzero(img.max(axis=2) > thresh)
    return ys, xs


def test_a_gradient_is_drawn_as_the_normals_it_stands_for():
    rng = np.random.default_rng(3)
    g = rng.normal(size=(6, 7, 2)) * 2
    g[0, 0] = (0.0, 0.0)
    g[0, 1] = (1.0, 0.0)
    rgb = thumbnail_rgb("gradient", g)
    n = np.dstack([-g[..., 0], -g[..., 1], np.ones((6, 7))])
    n /= np.sqrt((n ** 2).sum(axis=2))[..., None]
    want = np.floor((n + 1.0) / 2.0 * 255.0 + 0.5).astype(np.uint8)
    np.testing.assert_array_equal(rgb, want)
    assert tuple(rgb[0, 0]) == (128, 128, 255)
    np.testing.assert_array_equal(rgb, thumbnail_rgb("normals", n))


def test_images_are_clipped_and_grey_is_repeated():
    a = np.array([[-0.3, 0.0, 0.5, 1.0, 1.7, np.nan]], np.float32)
    rgb = thumbnail_rgb("image", a)
    assert rgb.shape == (1, 6, 3) and rgb.dtype == np.uint8
    np.testing.assert_array_equal(rgb[0, :, 0], [0, 0, 128, 255, 255, 0])
    assert np.array_equal(rgb[..., 0], rgb[..., 2])
    rgba = np.zeros((2, 2, 4), np.float32)
    rgba[..., 0], rgba[..., 3] = 1.0, 0.5
    assert thumbnail_rgb("image", rgba).shape == (2, 2, 3)
    assert tuple(thumbnail_rgb("image", rgba)[0, 0]) == (255, 0, 0)
    m = thumbnail_rgb("mask", np.array([[True, False]]))
    assert tuple(m[0, 0]) == (255, 255, 255) and tuple(m[0, 1]) == (0, 0, 0)


def test_a_height_is_brighter_where_it_is_higher_on_a_plane():
    """On a plane the shading is even, so the normalised height alone orders the pixels; a
    flat or non-finite height is an even grey; an unknown type has no picture."""
    z = 5.0 + np.tile(np.arange(40, dtype=np.float32) * 0.05, (20, 1))
    rgb = thumbnail_rgb("height", z).astype(int)
    assert np.all(np.diff(rgb[10, 2:-2, 0]) >= 0) and rgb[10, -3, 0] - rgb[10, 2, 0] > 80
    assert rgb[10, 2:-2, 0].max() < 250  # the normalised height spans [0, 1], not more
    flat = thumbnail_rgb("height", np.zeros((5, 5), np.float32))
    nan = thumbnail_rgb("height", np.full((5, 5), np.nan, np.float32))
    assert len(np.unique(flat)) == 1 and np.array_equal(flat, nan) and 0 < flat[0, 0, 0] < 255
    assert thumbnail_rgb("table", z) is None


def test_labels_get_one_distinct_colour_each_and_the_background_dark_grey():
    lab = np.repeat(np.arange(8, dtype=np.int32)[None], 3, axis=0)
    lab[2, 0] = -4  # below the range: drawn as the background
    rgb = thumbnail_rgb("labels", lab)
    assert rgb.shape == (3, 8, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0, 0]) == (40, 40, 40) and tuple(rgb[2, 0]) == (40, 40, 40)
    colours = {tuple(rgb[0, k]) for k in range(8)}
    assert len(colours) == 8 and np.array_equal(rgb[0], rgb[1])
    assert all(max(c) > 150 for c in list(colours - {(40, 40, 40)}))  # bright, saturated hues


def test_meshes_are_drawn_from_above_and_flat_or_empty_ones_are_skipped():
    from types import SimpleNamespace

    def mesh(v, f):
        return SimpleNamespace(vertices=np.array(v, float), faces=np.array(f, np.int64))

    top = mesh([[0, 0, 2], [10, 0, 2], [10, 5, 2], [0, 5, 2]], [[0, 1, 2], [0, 2, 3]])
    rgb = thumbnail_rgb("mesh", top)
    assert rgb.shape == (128, 256, 3)  # x across, y up, the longer side 256 px
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) == 1 and rgb.max() > 60  # a lit top
    assert thumbnail_rgb("mesh", mesh(np.zeros((0, 3)), np.zeros((0, 3)))) is None
    assert thumbnail_rgb("mesh", mesh(top.vertices, np.zeros((0, 3)))) is None
    line = mesh([[0, 0, 0], [0, 0, 1], [0, 0, 2]], [[0, 1, 2]])
    assert thumbnail_rgb("mesh", line) is None  # no extent seen from above


# ----------------------------------------------------------------------------- the sheet

def test_thumbnails_keep_their_aspect_centred_on_a_grey_cell():
    """A wide picture fills the cell's width and is centred vertically on the cell grey (24);
    a small one is enlarged without blending its pixels."""
    wide = np.zeros((20, 40), bool)
    wide[:, 20:] = True
    img = contact_sheet([("w", "mask", wide)], thumb=64)
    cell, _ = _cell(img, 0, 1, 64)
    assert np.all(cell[:16] == 24) and np.all(cell[48:] == 24)
    assert np.all(cell[16:48, :32] == 0) and np.all(cell[16:48, 32:] == 255)
    checker = np.array([[True, False], [False, True]])
    cell, _ = _cell(contact_sheet([("c", "mask", checker)], thumb=64), 0, 1, 64)
    assert np.all(cell[:32, :32] == 255) and np.all(cell[:32, 32:] == 0)
    assert np.all(cell[32:, :32] == 0) and np.all(cell[32:, 32:] == 255)


def test_a_note_replaces_the_type_name_and_odd_items_are_skipped():
    m = np.ones((10, 10), bool)
    plain = contact_sheet([("a", "mask", m)], thumb=64)
    noted = contact_sheet([("a", "mask", m, "a note")], thumb=64)
    assert plain.shape == noted.shape and not np.array_equal(plain, noted)
    assert np.array_equal(plain[:64 + 2], noted[:64 + 2])
    skipped = contact_sheet([("a", "mask", m), ("bad", "normals", np.zeros(5)),
                             ("none", "height", None)], thumb=64)
    assert np.array_equal(skipped, plain)
    assert contact_sheet([("a", "mask", m)], thumb=4).shape == contact_sheet(
        [("a", "mask", m)], thumb=16).shape  # 16 px at the least


def test_nothing_to_show_is_written_across_the_middle_of_an_empty_sheet():
    for thumb in (64, 256):
        img = contact_sheet([("what", "unknown", 1)], thumb=thumb)
        assert img.shape[1] == thumb and thumb < img.shape[0] < 1.5 * thumb
        ys, xs = _lit_rows_cols(img)
        assert len(ys) > 20
        assert thumb // 2 - thumb // 8 <= ys.min() and ys.max() <= thumb // 2 + thumb // 16
        assert xs.min() >= 4 and xs.max() < thumb - 4
        assert img.max() <= 200  # in grey


def test_a_label_that_fits_is_written_in_full_and_a_long_one_stays_in_its_cell():
    m = np.ones((10, 10), bool)
    for thumb in (64, 256):
        a = contact_sheet([("height", "mask", m)], thumb=thumb)
        b = contact_sheet([("heighx", "mask", m)], thumb=thumb)
        assert not np.array_equal(a, b)  # the last letter is drawn
        a = contact_table([[("height", "mask", m)]], thumb=thumb)
        b = contact_table([[("heighx", "mask", m)]], thumb=thumb)
        assert not np.array_equal(a, b)
    for item in (("x" * 80, "mask", m), ("b", "mask", m, "x" * 80)):
        img = contact_sheet([item, ("b", "mask", m)], columns=2, thumb=64)
        _, band = _cell(img, 0, 2, 64)
        assert band.max() > 150
        gap = 2
        assert not img[64 + gap:, 64 + gap:64 + 2 * gap].any()  # nothing drawn in the gap
        assert not img[64 + gap:, 64:64 + gap].any()  # nor at the cell's edge


# ----------------------------------------------------------------------------- the table

def _table_band(img, thumb, rows, extra=0):
    gap = max(2, thumb // 32)
    band = (img.shape[0] - (rows + 1) * gap - extra) / rows - thumb
    return band, gap


def test_table_layout_cells_and_empty_cells():
    """Rows of cells of one size, the widest row setting the width; a cell's picture is the
    sheet's thumbnail of the same item; an empty cell is left black."""
    m = np.zeros((12, 12), bool)
    m[3:9, 2:10] = True
    z = np.tile(np.arange(12, dtype=np.float32), (12, 1))
    cells = [[("a", "mask", m), None, ("c", "height", z)], [("d", "mask", ~m)]]
    thumb = 64
    img = contact_table(cells, thumb=thumb)
    assert img.dtype == np.uint8 and img.ndim == 3
    band, gap = _table_band(img, thumb, 2)
    assert img.shape[1] == 3 * thumb + 4 * gap
    assert band == int(band) and 8 < band < thumb / 2
    band = int(band)
    sheet = contact_sheet([("a", "mask", m), ("c", "height", z)], columns=2, thumb=thumb)
    cell_a = img[gap:gap + thumb, gap:gap + thumb]
    cell_c = img[gap:gap + thumb, 3 * gap + 2 * thumb:3 * gap + 3 * thumb]
    np.testing.assert_array_equal(cell_a, sheet[gap:gap + thumb, gap:gap + thumb])
    np.testing.assert_array_equal(cell_c,
                                  sheet[gap:gap + thumb, 2 * gap + thumb:2 * gap + 2 * thumb])
    assert not img[:, 2 * gap + thumb:2 * gap + 2 * thumb].any()  # the empty cell
    y = 2 * gap + thumb + band
    sheet = contact_sheet([("d", "mask", ~m)], thumb=thumb)
    np.testing.assert_array_equal(img[y:y + thumb, gap:gap + thumb],
                                  sheet[gap:gap + thumb, gap:gap + thumb])
    assert img[y + thumb:y + thumb + band, gap:gap + thumb].max() > 150  # its label
    assert not img[y:, 2 * gap + thumb:].any()  # the second row is one cell long


def test_failed_and_undrawable_cells_say_so_in_red():
    thumb = 64
    img = contact_table([[("one", None, None), ("two", "unknown", 3), ("three", "mask", None)]],
                        thumb=thumb)
    band, gap = _table_band(img, thumb, 1)
    cells = [img[gap:gap + thumb, gap + c * (thumb + gap):gap + c * (thumb + gap) + thumb]
             for c in range(3)]
    for cell in cells:
        red = (cell[..., 0] > 150) & (cell[..., 1] < 140)
        assert red.any() and (cell == 24).all(axis=2).mean() > 0.8  # on the cell grey
        ys = np.nonzero(red)[0]
        assert thumb // 4 < ys.mean() < 3 * thumb // 4  # across the middle
    assert not np.array_equal(cells[0], cells[1])  # "failed" and "not drawable"
    assert np.array_equal(cells[1], cells[2])


def test_table_title_column_and_row_labels():
    """A title adds a band on top, column labels another; row labels a margin at the left,
    as wide as the widest label (at most two thumbnails); all of them are written."""
    m = np.ones((8, 8), bool)
    cells = [[("a", "mask", m), ("b", "mask", m)], [("c", "mask", m), ("d", "mask", m)]]
    thumb = 64
    plain = contact_table(cells, thumb=thumb)
    band, gap = _table_band(plain, thumb, 2)
    band = int(band)
    titled = contact_table(cells, thumb=thumb, title="a title")
    assert titled.shape == (plain.shape[0] + band, plain.shape[1], 3)
    assert titled[:band].max() > 150 and np.array_equal(titled[band:], plain)
    cols = contact_table(cells, col_labels=["left", "right"], thumb=thumb)
    assert cols.shape == titled.shape and np.array_equal(cols[band:], plain)
    yellow = (cols[:band, ..., 0] > 150) & (cols[:band, ..., 2] < 110)
    assert yellow[:, :gap + thumb].any() and yellow[:, 2 * gap + thumb:].any()
    both = contact_table(cells, col_labels=["l", "r"], thumb=thumb, title="t")
    assert both.shape[0] == plain.shape[0] + 2 * band
    rows = contact_table(cells, row_labels=["first", "second"], thumb=thumb)
    left = rows.shape[1] - plain.shape[1]
    both = contact_table(cells, row_labels=["first", "second"], col_labels=["l", "r"],
                         thumb=thumb)
    yellow = (both[:band, ..., 0] > 150) & (both[:band, ..., 2] < 110)
    xs = np.nonzero(yellow.any(axis=0))[0]
    assert xs.min() >= left + gap  # above the first column, right of the row labels
    assert 2 * gap < left < thumb
    assert np.array_equal(rows[:, left:], plain)
    lit = rows[:, :left].max(axis=2) > 150
    ys = np.nonzero(lit)[0]
    assert lit[:gap + thumb].any() and lit[2 * gap + thumb + band:].any()
    assert ys.min() > thumb // 4  # written beside the middle of its row
    long = contact_table(cells, row_labels=["x" * 100, "y"], thumb=thumb)
    assert long.shape[1] - plain.shape[1] == 2 * thumb


def test_an_empty_table_is_a_small_black_picture():
    img = contact_table([])
    assert img.dtype == np.uint8 and img.ndim == 3 and not img.any()
    assert contact_table([[None, None]], thumb=32).shape[1] == 2 * 32 + 3 * 2


def test_the_two_lines_under_a_thumbnail_stay_in_its_band():
    """The label and the type name (or note) both fit in the band under the thumbnail: nothing
    is drawn over the next row's thumbnail or in the gaps."""
    black = np.zeros((10, 10), bool)
    for thumb in (64, 256):
        img = contact_sheet([("Agy", "mask", black, "Agy note"), ("Agy", "mask", black)],
                            columns=1, thumb=thumb)
        gap = max(2, thumb // 32)
        ch = (img.shape[0] - 3 * gap) // 2
        band = ch - thumb
        for r in range(2):
            y = gap + r * (ch + gap)
            assert not img[y:y + thumb].any()  # the black thumbnail, untouched
            lines = img[y + thumb:y + ch].max(axis=2)
            assert lines[:band // 2].max() > 200 and lines[band // 2:].max() > 100  # two lines
            assert not img[y + ch:y + ch + gap].any()


def test_a_label_too_wide_is_cut_to_its_longest_beginning_that_fits_with_a_tilde():
    import cv2

    from nodes.sheet import _text

    font = cv2.FONT_HERSHEY_SIMPLEX
    for text, width in (("a label far too long for its cell", 90), ("short", 90),
                        ("caf\u00e9 au lait", 60), ("wide", 12)):
        shown = text.encode("ascii", "replace").decode()
        if cv2.getTextSize(shown, font, 0.4, 1)[0][0] > width:
            fits = [k for k in range(len(shown) - 1)
                    if cv2.getTextSize(shown[:k] + "~", font, 0.4, 1)[0][0] <= width]
            k = max(fits, default=0)
            shown = shown[:k] + "~" if k > 0 else ""
        got = np.zeros((20, 120, 3), np.uint8)
        _text(got, text, 3, 14, width, 0.4, (255, 255, 255))
        want = np.zeros_like(got)
        cv2.putText(want, shown, (3, 14), font, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        assert np.array_equal(got, want), (text, shown)


def test_columns_are_as_asked_but_never_more_than_the_items():
    m = np.ones((8, 8), bool)
    items = [(str(k), "mask", m) for k in range(3)]
    gap = 2
    for columns, cols in ((1, 1), (2, 2), (3, 3), (10, 3), (0, 2), (None, 2)):
        img = contact_sheet(items, columns=columns, thumb=32)
        assert img.shape[1] == cols * 32 + (cols + 1) * gap, columns
        rows = -(-3 // cols)
        band = (img.shape[0] - (rows + 1) * gap) / rows - 32
        assert band == int(band) and band > 8


def _mesh(v, f):
    from types import SimpleNamespace

    return SimpleNamespace(vertices=np.array(v, float), faces=np.array(f, np.int64))


def test_a_mesh_top_view_covers_its_faces_pixel_for_pixel_in_any_units():
    """A triangle seen from above: a pixel is drawn where its centre lies in the triangle,
    black elsewhere; the picture does not depend on the mesh's units; no finite extent, no
    picture."""
    tri = _mesh([[0, 0, 1], [10, 0, 1], [10, 5, 3]], [[0, 1, 2]])
    rgb = thumbnail_rgb("mesh", tri)
    assert rgb.shape == (128, 256, 3)
    s = 10.0 / 256
    yc = 5.0 - (np.arange(128)[:, None] + 0.5) * s  # y up: row 0 at the top
    xc = (np.arange(256)[None, :] + 0.5) * s
    inside = yc < xc / 2
    edge = np.abs(yc - xc / 2) < 0.6 * s
    drawn = rgb.max(axis=2) > 0
    assert np.array_equal(drawn[~edge], inside[~edge])
    big = _mesh(tri.vertices * 25.4, tri.faces)
    np.testing.assert_array_equal(thumbnail_rgb("mesh", big), rgb)
    bad = _mesh([[0, 0, 0], [np.nan, 0, 0], [1, 1, 0]], [[0, 1, 2]])
    assert thumbnail_rgb("mesh", bad) is None


def test_thumbnails_of_thin_and_large_pictures():
    """A one-row picture stays one row high (centred); a picture larger than the cell is
    averaged down (a one-pixel checker becomes an even grey), not sampled."""
    row = np.ones((1, 200), bool)
    cell, _ = _cell(contact_sheet([("r", "mask", row)], thumb=64), 0, 1, 64)
    lit = np.nonzero((cell == 255).all(axis=(1, 2)))[0]
    assert list(lit) == [31]
    assert np.all(cell[:31] == 24) and np.all(cell[32:] == 24)
    checker = (np.add.outer(np.arange(128), np.arange(128)) % 2).astype(bool)
    cell, _ = _cell(contact_sheet([("c", "mask", checker)], thumb=64), 0, 1, 64)
    assert np.all(np.abs(cell.astype(int) - 128) <= 1)


def test_label_bands_are_sized_for_the_thumbnail():
    """Labels scale with the thumbnail, but not below a legible size: the band under a
    thumbnail (two lines in a sheet, one in a table) stays a small part of a large cell."""
    m = np.ones((8, 8), bool)
    for thumb in (32, 64, 256):
        gap = max(2, thumb // 32)
        sheet = contact_sheet([("a", "mask", m)], thumb=thumb)
        band = sheet.shape[0] - 2 * gap - thumb
        table = contact_table([[("a", "mask", m)]], thumb=thumb)
        tband = table.shape[0] - 2 * gap - thumb
        assert 20 < band < 48 and 12 < tband < 32 and tband < band, (thumb, band, tband)


def test_label_colours_walk_the_hues_by_the_golden_ratio():
    import cv2

    lab = np.arange(1, 9, dtype=np.int32)[None]
    rgb = thumbnail_rgb("labels", np.concatenate([np.zeros((1, 1), np.int32), lab], axis=1))
    hsv = cv2.cvtColor(rgb[:, 1:].astype(np.uint8), cv2.COLOR_RGB2HSV)[0].astype(float)
    want = (np.arange(1, 9) * 0.6180339887) % 1.0 * 180.0
    dh = np.abs(hsv[:, 0] - want)
    assert np.all(np.minimum(dh, 180 - dh) <= 3), (hsv[:, 0], want)
    assert np.all(np.abs(hsv[:, 1] - 200) <= 4) and np.all(np.abs(hsv[:, 2] - 230) <= 2)
