"""What keeps large panels cheap in nodes/carve, checked against plain formulas: the cells'
bounds by bands, the blocks' maxima, the figures and the preview taken by bands of rows, the
G-code kernel against a line-by-line writer, the clearance threshold, and drop-cutter heights
that do not depend on the order the points come in."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from nodes.carve import dropcutter, picture, toolpath
from nodes.carve.dropcutter import clearance, drop_cutter, relief_surface, vertex_blocks
from nodes.carve.gcode import gcode, number, tenths_um
from nodes.carve.toolpath import FEED, PLUNGE, RAPID, Toolpath, finishing, summary
from nodes.carve.tools import Tool
from nodes.shade import lambert_shade


def rough(shape, seed=0, amp=3.0):
    rng = np.random.default_rng(seed)
    return 4.0 + amp * ndimage.gaussian_filter(rng.normal(size=shape), 3.0)


def test_the_cell_bounds_are_the_highest_corners_by_bands(monkeypatch):
    monkeypatch.setattr(dropcutter, "BAND", 4)
    t = rough((37, 53))
    s = relief_surface(t, 0.1)
    z = s.z
    corners = np.maximum(np.maximum(z[:-1, :-1], z[:-1, 1:]), np.maximum(z[1:, :-1], z[1:, 1:]))
    np.testing.assert_array_equal(s.cellmax, corners)
    np.testing.assert_array_equal(s.blockmax, vertex_blocks(corners))


@pytest.mark.parametrize("shape,nb", [((17, 23), 8), ((16, 8), 8), ((5, 40), 3)])
def test_vertex_blocks_are_the_maxima_of_each_block(shape, nb):
    z = np.random.default_rng(1).normal(size=shape).astype(np.float32)
    got = vertex_blocks(z, nb)
    assert got.shape == (-(-shape[0] // nb), -(-shape[1] // nb))
    for i in range(got.shape[0]):
        for j in range(got.shape[1]):
            assert got[i, j] == z[i * nb:(i + 1) * nb, j * nb:(j + 1) * nb].max()


def test_the_figures_by_bands_are_those_of_the_whole_arrays(monkeypatch):
    monkeypatch.setattr(toolpath, "BAND", 7)
    rng = np.random.default_rng(2)
    target = rng.uniform(2, 6, (30, 11))
    cut = target + rng.uniform(-1e-5, 0.2, target.shape)
    closed = (target + rng.uniform(0, 0.1, target.shape)).astype(np.float32)
    fg = rng.uniform(size=target.shape) > 0.4
    fg[7:14] = False  # one band holds no foreground
    got = summary([], cut, target, closed, fg, 5000.0)
    assert got["max_left_mm"] == max((cut - target)[fg].max(), 0.0)
    assert got["max_scallop_mm"] == max((cut - closed.astype(np.float64))[fg].max(), 0.0)
    assert got["max_gouge_mm"] == max((target - cut).max(), 0.0)
    none = summary([], cut, target, closed, np.zeros_like(fg), 5000.0)
    assert none["max_left_mm"] == 0.0 and none["max_scallop_mm"] == 0.0


def test_the_preview_by_bands_shades_as_the_whole_picture(monkeypatch):
    monkeypatch.setattr(picture, "BAND", 5)
    t = rough((23, 19), seed=3)
    got = picture.path_picture(t, 0.2, [])
    grey = 0.15 + 0.85 * lambert_shade(t / 0.2)
    assert got.dtype == np.float32 and got.shape == (23, 19, 3)
    np.testing.assert_array_equal(got, np.repeat(grey[:, :, None], 3, axis=2))


def test_the_preview_with_moves_is_the_same_whatever_the_bands(monkeypatch):
    t = rough((41, 33), seed=4)
    s = relief_surface(t, 0.25)
    path = finishing(s, Tool("ball", 2.0), stepover_mm=1.0, top_mm=float(t.max()))
    whole = picture.path_picture(t, 0.25, [path])
    monkeypatch.setattr(picture, "BAND", 4)
    np.testing.assert_array_equal(picture.path_picture(t, 0.25, [path]), whole)
    assert (whole != picture.path_picture(t, 0.25, [])).any()  # the moves were drawn


def reference_gcode(path: Toolpath) -> str:
    """The program written line by line from the rules (docs/carving.md)."""
    safe = number(path.safe_mm)
    lines = ["G21", "G90", "G17", f"G0 Z{safe}", f"M3 S{number(path.spindle_rpm)}"]
    at, rate = [None, None, safe], None
    for (x, y, z), move in zip(path.points, path.moves):
        texts = [number(x), number(y), number(z - path.top_mm)]
        words = [a + t for a, t, c in zip("XYZ", texts, at) if t != c]
        if not words:
            continue
        if move == RAPID:
            lines.append("G0 " + " ".join(words))
        else:
            r = path.plunge_mm_min if move == PLUNGE else path.feed_mm_min
            if r != rate:
                words.append("F" + number(r))
                rate = r
            lines.append("G1 " + " ".join(words))
        at = texts
    if at[2] != safe:
        lines.append(f"G1 Z{safe}" + ("" if rate == path.feed_mm_min
                                      else f" F{number(path.feed_mm_min)}"))
    return "\n".join(lines + ["M5", "M30"]) + "\n"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_g_code_kernel_writes_what_the_rules_say(seed):
    rng = np.random.default_rng(seed)
    n = 3000
    pts = np.round(rng.uniform(-50, 250, (n, 3)), int(rng.integers(1, 6)))
    pts[rng.uniform(size=n) < 0.3, 0] = 12.5  # repeated coordinates are left out
    pts[rng.uniform(size=n) < 0.1] = pts[0]  # and repeated points
    pts[5:9, 2] = 7.00005  # near a half of the last digit, both ways after the offset
    moves = rng.choice([RAPID, FEED, PLUNGE], n).astype(np.int8)
    path = Toolpath(Tool("ball", 3.0), pts, moves, top_mm=7.0, safe_mm=5.0,
                    feed_mm_min=float(rng.choice([900.0, 1234.5])), plunge_mm_min=300.0,
                    spindle_rpm=16000.0, passes=1)
    assert gcode(path) == reference_gcode(path)


def test_tenths_are_what_number_writes():
    rng = np.random.default_rng(5)
    v = np.concatenate([rng.uniform(-1e5, 1e5, 20000),
                        rng.integers(-10**9, 10**9, 20000) / 1e4 + 5e-5,
                        [0.0, -0.0, -4e-5, -5e-5, 5e-5, 2.00005, 1e5, -1e5]])
    n = tenths_um(v)
    for x, k in zip(v, n):
        whole, frac = divmod(abs(int(k)), 10000)
        text = ("-" if k < 0 else "") + str(whole) + (f".{frac:04d}".rstrip("0") if frac else "")
        assert text == number(x), x


def moves_over(t, spacing, rng, count=400):
    """Random short and long moves a little above and below the surface."""
    h, w = t.shape
    a = np.column_stack([rng.uniform(0, w * spacing, count), rng.uniform(0, h * spacing, count)])
    b = a + rng.normal(0, 1.5, a.shape)
    za = t.max() + rng.uniform(-2.0, 0.5, count)
    zb = za + rng.normal(0, 0.3, count)
    return np.column_stack([a, za]), np.column_stack([b, zb])


@pytest.mark.parametrize("kind", ["ball", "flat", "vbit"])
def test_clearance_with_a_threshold_finds_every_deeper_dip_exactly(kind):
    t = rough((40, 50), seed=6)
    s = relief_surface(t, 0.2)
    tool = Tool(kind, 2.0)
    a, b = moves_over(t, 0.2, np.random.default_rng(7))
    exact, where = clearance(s, tool, a, b)
    got, got_where = clearance(s, tool, a, b, threshold=0.05)
    deep = exact > 0.05
    assert deep.any() and (~deep).any()
    np.testing.assert_array_equal(got[deep], exact[deep])
    np.testing.assert_array_equal(got_where[deep], where[deep])
    assert np.all(got[~deep] <= 0.05)


def test_clearance_is_the_dip_below_each_vertex_by_sampling_the_move():
    t = rough((30, 30), seed=8)
    s = relief_surface(t, 0.2)
    tool = Tool("ball", 2.0)
    a, b = moves_over(t, 0.2, np.random.default_rng(9), count=60)
    got, _ = clearance(s, tool, a, b)
    X, V = np.meshgrid(s.xs, s.vs)
    Y = s.height_mm - V
    r = tool.radius
    for k in range(len(a)):
        u = np.linspace(0.0, 1.0, 801)[:, None]
        p = (1 - u) * a[k] + u * b[k]
        best = -np.inf
        for x, y, z in p:
            d2 = (X - x) ** 2 + (Y - y) ** 2
            under = d2 <= r * r
            if under.any():
                surface = z + r - np.sqrt(np.maximum(r * r - d2[under], 0.0))
                best = max(best, float((s.z[under] - surface).max()))
        # sampling the move finds a dip no deeper, and nearly as deep
        assert got[k] >= best - 1e-9
        assert got[k] <= best + 2e-3


def test_drop_cutter_heights_do_not_depend_on_the_order_of_the_points():
    t = rough((60, 70), seed=10, amp=6.0)
    s = relief_surface(t, 0.1)
    rng = np.random.default_rng(11)
    x = np.concatenate([np.linspace(0, 7, 500), rng.uniform(0, 7, 500)])
    y = np.concatenate([np.full(500, 3.05), rng.uniform(0, 6, 500)])
    for kind in ("ball", "flat", "vbit"):
        tool = Tool(kind, 1.5)
        along = drop_cutter(s, tool, x, y)
        order = rng.permutation(len(x))
        shuffled = np.empty_like(along)
        shuffled[order] = drop_cutter(s, tool, x[order], y[order])
        np.testing.assert_array_equal(shuffled, along)
        one = np.array([drop_cutter(s, tool, x[k:k + 1], y[k:k + 1])[0] for k in range(0, 1000, 97)])
        np.testing.assert_array_equal(one, along[::97])
    assert dropcutter.RUN < 500  # the line spans several runs


def blend_share(pic, grey, colour):
    """Per pixel the share ``a`` with pic = grey (1 - a) + colour a, from the channel where
    the colour differs most from the grey, and what the other channels miss it by."""
    c = np.round(np.asarray(colour) * 255).astype(np.float32) / 255  # as drawn, on 8 bits
    k = int(np.argmax(np.abs(c - grey)))
    a = (pic[..., k] - grey) / (c[k] - grey)
    miss = np.abs(pic - (grey * (1 - a[..., None]) + c * a[..., None])).max(axis=2)
    return a, miss


@pytest.mark.parametrize("name", ["finishing", "roughing"])
def test_the_moves_are_their_colour_blended_over_the_shading(name):
    """On a flat relief every pixel is the shading's grey blended with the program's colour by
    a share from 0 (far from the lines) to ALPHA (on a line), anti-aliased in between: the
    lines' coverage and their colour go together; a rapid is drawn in its own colour, a plunge
    as a dot."""
    h, w, s = 24, 30, 0.5
    t = np.full((h, w), 3.0)
    grey = float(0.15 + 0.85 * lambert_shade(t / s)[0, 0])
    y = (h - 10 - 0.5) * s  # along row 10's centres, then a slanted line
    pts = np.array([[1.0, y, 3.0], [12.0, y, 3.0], [14.0, 3.0, 3.0], [14.0, 3.0, 2.0]])
    moves = np.array([RAPID, FEED, FEED, PLUNGE], np.int8)
    path = Toolpath(Tool("flat", 1.0), pts[:3], moves[:3], 3.0, 5.0, 1000.0, 300.0, 1e4, 1,
                    name=name)
    got = picture.path_picture(t, s, [path])
    a, miss = blend_share(got, grey, picture.COLOURS[name])
    assert np.all(miss[a > 0.02] < 5e-3)  # the 8 bits' rounding of colour and coverage
    assert np.all(a > -1e-6) and np.all(a < picture.ALPHA + 1e-6)
    assert np.all(a[10, 4:22] > 0.5)  # the horizontal line, nearly all covered
    rows = np.arange(h)[:, None]
    assert (a[:, 4:22] * rows).sum() / a[:, 4:22].sum() == pytest.approx(10.0, abs=0.05)
    np.testing.assert_allclose(a[[8, 12], 4:22], 0.0, atol=1e-6)  # nothing two rows off
    # the rapid's colour: a move at the safe height from the first point
    up = Toolpath(Tool("flat", 1.0), pts[:2], np.array([FEED, RAPID], np.int8), 3.0, 5.0,
                  1000.0, 300.0, 1e4, 1, name=name)
    a, miss = blend_share(picture.path_picture(t, s, [up]), grey, picture.RAPID_COLOUR)
    assert np.all(miss[a > 0.02] < 5e-3) and np.all(a[10, 4:22] > 0.5)
    # a plunge alone is a dot of the rapids' colour around its point
    dot = Toolpath(Tool("flat", 1.0), pts[2:], np.array([RAPID, PLUNGE], np.int8), 3.0, 5.0,
                   1000.0, 300.0, 1e4, 1, name=name)
    a, miss = blend_share(picture.path_picture(t, s, [dot]), grey, picture.RAPID_COLOUR)
    r, c = h - 3.0 / s - 0.5, 14.0 / s - 0.5  # its point, between four pixels
    assert a[int(r), int(c)] == pytest.approx(picture.ALPHA, abs=1e-6)
    ring = np.hypot(*(np.mgrid[0:h, 0:w] - np.array([r, c])[:, None, None]))
    assert np.all(a[ring > 4.5] < 1e-6) and np.all(miss[a > 0.02] < 5e-3)
    # on a pixel's centre, the dot's weight is there
    at = np.array([[10.25, 4.75, 5.0], [10.25, 4.75, 3.0]])  # column 20, row 14
    dot = Toolpath(Tool("flat", 1.0), at, np.array([RAPID, PLUNGE], np.int8), 3.0, 5.0,
                   1000.0, 300.0, 1e4, 1, name=name)
    a, _ = blend_share(picture.path_picture(t, s, [dot]), grey, picture.RAPID_COLOUR)
    yy, xx = np.mgrid[0:h, 0:w]
    assert a[14, 20] == pytest.approx(picture.ALPHA, abs=1e-6)
    assert (a * yy).sum() / a.sum() == pytest.approx(14.0, abs=0.3)
    assert (a * xx).sum() / a.sum() == pytest.approx(20.0, abs=0.3)
    # moves that go nowhere but down draw nothing: a rapid in place, a lift
    still = Toolpath(Tool("flat", 1.0), np.array([at[0], at[0], at[0] + [0, 0, 1.0]]),
                     np.array([RAPID, RAPID, FEED], np.int8), 3.0, 5.0, 1000.0, 300.0, 1e4,
                     1, name=name)
    np.testing.assert_array_equal(picture.path_picture(t, s, [still]),
                                  picture.path_picture(t, s, []))
