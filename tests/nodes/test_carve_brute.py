"""The carving kernels (nodes/carve) against brute force on small height fields: the drop-cutter
against the tool dropped over a dense grid of the triangulated top, the swept surface and the
clearance against the tool moved in fine steps, the tools' discs against their definition."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from nodes.carve.dropcutter import (clearance, drop_cutter, relief_surface, sweep_segments,
                                    vertex_blocks)
from nodes.carve.tools import MAX_SLOPE, Tool, disc, structure

KINDS = [Tool("ball", 1.6), Tool("flat", 1.4), Tool("vbit", 1.8, 90.0), Tool("vbit", 1.5, 140.0)]
IDS = ["ball", "flat", "vbit90", "vbit140"]


def field(shape=(7, 9), seed=0, amp=0.6):
    """A bumpy height field (mm) with a spike and a pit."""
    rng = np.random.default_rng(seed)
    z = 3.0 + amp * ndimage.gaussian_filter(rng.normal(size=shape), 1.0) * 3
    z[2, 3] += 0.8
    z[4, 6] -= 0.9
    return z


def top_height(surface, x, v):
    """The triangulated top's height at (x, v) (v mm down from the top edge): each cell cut
    along the diagonal from its lower-left to its upper-right corner (the module's docstring)."""
    xs, vs, z = surface.xs, surface.vs, surface.z
    j = np.clip(np.searchsorted(xs, x, side="right") - 1, 0, len(xs) - 2)
    i = np.clip(np.searchsorted(vs, v, side="right") - 1, 0, len(vs) - 2)
    u = (x - xs[j]) / (xs[j + 1] - xs[j])  # 0 at the left, 1 at the right
    w = (vs[i + 1] - v) / (vs[i + 1] - vs[i])  # 0 at the bottom, 1 at the top
    bl, br, tr, tl = z[i + 1, j], z[i + 1, j + 1], z[i, j + 1], z[i, j]
    lower = bl + u * (br - bl) + w * (tr - br)  # (bl, br, tr): u >= w
    upper = bl + w * (tl - bl) + u * (tr - tl)  # (bl, tr, tl): w >= u
    return np.where(u >= w, lower, upper)


def dense_top(surface, step):
    """The top sampled on a grid of ``step`` (a divisor of half a pixel, so that it holds every
    vertex and the cells' sides), as flat arrays x, y, z."""
    n_x = int(round(surface.width_mm / step))
    n_v = int(round(surface.height_mm / step))
    x = np.linspace(0.0, surface.width_mm, n_x + 1)
    v = np.linspace(0.0, surface.height_mm, n_v + 1)
    return x, surface.height_mm - v, top_height(surface, *np.meshgrid(x, v))


RIM = np.cos(np.linspace(0, 2 * np.pi, 4001)), np.sin(np.linspace(0, 2 * np.pi, 4001))


def brute_drop(surface, tool, top, px, py):
    """The highest tip over the samples: max of z(q) - profile(|q - p|) over |q - p| <= R."""
    x, y, Z = top  # y falls with the row
    step = x[1] - x[0]
    out = np.empty(len(px))
    for k, (qx, qy) in enumerate(zip(px, py)):
        c0, c1 = np.searchsorted(x, [qx - tool.radius - step, qx + tool.radius + step])
        r0, r1 = np.searchsorted(-y, [-qy - tool.radius - step, -qy + tool.radius + step])
        d = np.hypot(x[None, c0:c1] - qx, y[r0:r1, None] - qy)
        under = d <= tool.radius
        best = (Z[r0:r1, c0:c1][under] - tool.profile(d[under])).max() if under.any() else -np.inf
        # and the rim, where a flat's or a V-bit's contact often is
        rx, ry = qx + tool.radius * RIM[0], qy + tool.radius * RIM[1]
        on = (rx >= 0) & (rx <= x[-1]) & (ry >= 0) & (ry <= y[0])
        if on.any():
            rim = top_height(surface, rx[on], y[0] - ry[on]) - tool.height()
            best = max(best, rim.max())
        out[k] = best
    return out


@pytest.fixture(scope="module")
def bumpy():
    spacing = 0.4
    s = relief_surface(field(), spacing)
    return s, dense_top(s, spacing / 40)


@pytest.mark.parametrize("tool", KINDS, ids=IDS)
def test_drop_cutter_is_the_tool_dropped_over_a_dense_grid_of_the_top(bumpy, tool):
    """Never below the samples (the tool cuts into none of them), and no higher than the
    samples' spacing allows: at points inside, on the edges and corners, and beyond the plate
    within the tool's reach."""
    s, top = bumpy
    rng = np.random.default_rng(1)
    w, h = s.width_mm, s.height_mm
    px = np.concatenate([rng.uniform(0, w, 20), [0.0, w, 0.0, w, 0.2, w - 0.2, 1.0, 2.2],
                         [-0.5, w + 0.6, 1.3, 2.5], (np.arange(9) + 0.5) * 0.4])
    py = np.concatenate([rng.uniform(0, h, 20), [0.0, h, h, 0.0, 1.0, 1.4, 0.0, h],
                         [1.0, 2.0, -0.5, h + 0.7], np.full(9, h - 2.5 * 0.4)])
    got = drop_cutter(s, tool, px, py)
    ref = brute_drop(s, tool, top, px, py)
    assert np.all(np.isfinite(got))
    assert np.all(got >= ref - 1e-9)
    # the grid misses a contact between its points by the step times the slope there
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-3 if tool.kind != "vbit" else 8e-3)


def test_drop_cutter_beyond_the_tool_s_reach_of_the_plate_finds_nothing(bumpy):
    s, _ = bumpy
    tool = Tool("ball", 1.0)
    x = np.array([-0.51, s.width_mm + 0.51, 1.0, 1.0, -0.49])
    y = np.array([1.0, 1.0, -0.51, s.height_mm + 0.51, 1.0])
    got = drop_cutter(s, tool, x, y)
    assert np.all(got[:4] == -np.inf) and np.isfinite(got[4])
    assert drop_cutter(s, tool, x.reshape(5, 1), y.reshape(5, 1)).shape == (5, 1)


@pytest.mark.parametrize("kind,expect", [
    ("ball", lambda g, r: r * (math.sqrt(1 + g * g) - 1)),  # the centre r off the plane
    ("flat", lambda g, r: g * r),  # the rim uphill
    ("vbit", lambda g, r: max(g - 1.0, 0.0) * r),  # 90 degrees: the rim when steeper than 1
])
@pytest.mark.parametrize("gx,gy", [(0.3, -0.2), (1.2, 0.9), (-0.5, 0.0), (0.0, 0.7)])
def test_drop_cutter_on_a_plane_rests_where_the_analytic_contact_says(kind, expect, gx, gy):
    """On a tilted plane z = c + gx x + gy y the tip stops ``expect(g, R)`` above the plane
    under it (g the plane's slope), whatever the triangulation."""
    spacing, shape = 0.25, (24, 28)
    h, w = shape
    xc = (np.arange(w) + 0.5) * spacing
    yc = (h - np.arange(h) - 0.5) * spacing
    plane = 10.0 + gx * xc[None, :] + gy * yc[:, None]
    s = relief_surface(plane, spacing)
    tool = Tool(kind, 1.5, 90.0)
    rng = np.random.default_rng(2)
    px = rng.uniform(1.2, w * spacing - 1.2, 30)
    py = rng.uniform(1.2, h * spacing - 1.2, 30)
    got = drop_cutter(s, tool, px, py)
    under = 10.0 + gx * px + gy * py
    np.testing.assert_allclose(got - under, expect(math.hypot(gx, gy), tool.radius),
                               rtol=0, atol=1e-9)


def test_drop_cutter_on_a_ridge_touches_its_crest():
    """A roof ridge along a cells' diagonal is an edge of the triangulation: a flat mill
    anywhere over it stops at the crest's height under the disc, a ball whose centre is
    within R of the crest line rests on it (the centre sqrt(R^2 - d^2) above it)."""
    spacing, n = 0.2, 30
    c = (np.arange(n) + 0.5) * spacing
    X, Y = np.meshgrid(c, c[::-1])
    top = n * spacing
    dist = (X - Y) / math.sqrt(2)  # signed distance to the line x = y, along the diagonals
    ridge = 5.0 - 3.0 * np.abs(dist)  # steep sides: contacts stay on the crest
    s = relief_surface(ridge, spacing)
    rng = np.random.default_rng(3)
    t = rng.uniform(1.5, top - 1.5, 20)
    off = rng.uniform(-0.4, 0.4, 20)  # across the crest
    px = t + off / math.sqrt(2)
    py = t - off / math.sqrt(2)
    rad = 0.8
    flat = drop_cutter(s, Tool("flat", 2 * rad), px, py)
    np.testing.assert_allclose(flat, 5.0, rtol=0, atol=1e-9)
    ball = drop_cutter(s, Tool("ball", 2 * rad), px, py)
    np.testing.assert_allclose(ball, 5.0 + np.sqrt(rad ** 2 - off ** 2) - rad, rtol=0,
                               atol=1e-9)


def brute_sweep(shape, spacing, tool, a, b, n=1001):
    """The lowest tool surface over each pixel centre with its tip at ``n`` points along each
    segment (an upper bound of the exact envelope)."""
    h, w = shape
    X, Y = np.meshgrid((np.arange(w) + 0.5) * spacing, (h - np.arange(h) - 0.5) * spacing)
    out = np.full(shape, np.inf)
    u = np.linspace(0.0, 1.0, n)
    for pa, pb in zip(a, b):
        p = pa[None] + u[:, None] * (pb - pa)[None]
        d = np.hypot(X[None] - p[:, 0, None, None], Y[None] - p[:, 1, None, None])
        val = np.where(d <= tool.radius, p[:, 2, None, None] + tool.profile(d), np.inf)
        out = np.minimum(out, val.min(axis=0))
    return out


@pytest.mark.parametrize("tool", KINDS, ids=IDS)
def test_the_swept_surface_of_slanted_moves_is_the_tool_moved_in_fine_steps(tool):
    """Moves in every direction (slanted, along the axes, climbing and going down, a point)
    over a small grid: the exact envelope is no higher than the tool at any step along the
    move, and as high as the steps allow."""
    shape, spacing = (14, 17), 0.25
    a = np.array([[0.7, 0.9, 3.0], [3.9, 0.4, 2.0], [1.0, 3.0, 2.5], [0.3, 2.0, 1.0],
                  [2.0, 0.2, 4.0], [2.2, 2.2, 1.5], [4.5, 3.6, 2.0]])
    b = np.array([[3.6, 2.8, 3.4], [1.1, 3.1, 2.6], [3.8, 3.0, 1.5], [0.3, 0.1, 2.0],
                  [2.0, 3.3, 3.0], [2.2, 2.2, 1.0], [4.0, 1.0, 2.0]])
    got = sweep_segments(shape, spacing, tool, a, b)
    ref = brute_sweep(shape, spacing, tool, a, b)
    reach = np.isfinite(ref)
    assert np.array_equal(np.isfinite(got), reach) and reach.mean() > 0.5
    assert np.all(got[reach] <= ref[reach] + 1e-9)
    np.testing.assert_allclose(got[reach], ref[reach], rtol=0,
                               atol=1e-4 if tool.kind == "ball" else 2e-3)
    # one by one into an array already lowered: the lower of both
    start = np.full(shape, 2.4)
    for k in range(len(a)):
        sweep_segments(shape, spacing, tool, a[k:k + 1], b[k:k + 1], start)
    np.testing.assert_array_equal(start, np.minimum(got, 2.4))
    assert np.array_equal(sweep_segments(shape, spacing, tool, a[:0], b[:0]),
                          np.full(shape, np.inf))


def brute_clearance(surface, tool, a, b, n=601):
    """The deepest dip of the tool below a vertex with its tip at ``n`` points along each move
    (a lower bound), and the fraction of the move there."""
    X, V = np.meshgrid(surface.xs, surface.vs)
    Y = surface.height_mm - V
    u = np.linspace(0.0, 1.0, n)
    worst, where = np.full(len(a), -np.inf), np.zeros(len(a))
    for k in range(len(a)):
        p = a[k][None] + u[:, None] * (b[k] - a[k])[None]
        d = np.hypot(X[None] - p[:, 0, None, None], Y[None] - p[:, 1, None, None])
        dip = np.where(d <= tool.radius, surface.z[None] - p[:, 2, None, None]
                       - tool.profile(d), -np.inf)
        best = dip.reshape(n, -1).max(axis=1)
        if np.isfinite(best).any():
            worst[k] = best.max()
            where[k] = u[best.argmax()]
    return worst, where


@pytest.mark.parametrize("tool", KINDS, ids=IDS)
def test_clearance_is_the_deepest_dip_below_a_vertex_along_the_move(tool):
    s = relief_surface(field((10, 12), seed=4, amp=1.0), 0.3)
    rng = np.random.default_rng(5)
    n = 16
    a = np.column_stack([rng.uniform(-0.3, 3.9, n), rng.uniform(-0.3, 3.3, n),
                         rng.uniform(2.0, 5.0, n)])
    b = a + np.column_stack([rng.normal(0, 1.2, (n, 2)), rng.normal(0, 0.4, n)])
    b[:4, :2] = a[:4, :2]  # straight down or up
    b[4:6, 1] = a[4:6, 1]  # along x
    b[6:8, 0] = a[6:8, 0]  # along y
    b[8, :] = a[8, :]  # no move at all
    got, where = clearance(s, tool, a, b)
    ref, ref_where = brute_clearance(s, tool, a, b)
    assert np.array_equal(np.isfinite(got), np.isfinite(ref))
    fin = np.isfinite(ref)
    assert np.all(got[fin] >= ref[fin] - 1e-9)
    np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=3e-3)
    assert np.all((where >= 0) & (where <= 1))
    np.testing.assert_allclose(where[fin], ref_where[fin], rtol=0, atol=3e-3)
    if tool.kind == "ball":  # where it dips: the ball there dips as deep (a flat's or a
        # V-bit's deepest place is often on its rim, where a rounding decides)
        moving = fin & (np.hypot(*(b - a)[:, :2].T) > 0.05)
        at = a + where[:, None] * (b - a)
        again, _ = clearance(s, tool, at[moving], at[moving])
        np.testing.assert_allclose(again, got[moving], rtol=0, atol=3e-3)
    # the blocks given or not, the same answer
    same, same_where = clearance(s, tool, a, b, s.z, blocks=vertex_blocks(s.z))
    np.testing.assert_array_equal(same, got)
    np.testing.assert_array_equal(same_where, where)


# -- the tools ------------------------------------------------------------------------------

@pytest.mark.parametrize("radius_px", [0.5, 1.0, 1.7, 2.0, 3.0, 3.5, 4.2])
def test_a_tool_s_disc_is_every_offset_within_its_radius(radius_px):
    spacing = 0.25  # radius_px * spacing exact
    tool = Tool("ball", 2 * radius_px * spacing)
    half, prof, p = disc(tool, spacing)
    assert p == int(math.floor(radius_px + 1e-9))
    assert half.shape == (2 * p + 1,) and prof.shape == (2 * p + 1, 2 * p + 1)
    r2 = radius_px ** 2 * (1 + 1e-9)
    for dy in range(-p, p + 1):
        inside = [dx for dx in range(-p, p + 1) if dx * dx + dy * dy <= r2]
        assert half[dy + p] == max(abs(dx) for dx in inside)
        for dx in range(-p, p + 1):
            want = tool.profile(spacing * math.hypot(dx, dy)) if dx in inside else np.inf
            assert prof[dy + p, dx + p] == pytest.approx(want, abs=1e-12)
    on, st = structure(tool, spacing)
    np.testing.assert_array_equal(on, np.isfinite(prof))
    np.testing.assert_array_equal(st, np.where(on, -prof, 0.0))


def test_a_disc_whose_radius_is_a_whole_number_of_pixels_by_a_rounding_holds_its_rim():
    """0.3 mm / 0.1 mm is 2.9999999999999996 in floats: the offsets 3 pixels away are in."""
    half, prof, p = disc(Tool("flat", 0.6), 0.1)
    assert p == 3 and list(half) == [0, 2, 2, 3, 2, 2, 0]
    assert np.isfinite(prof[0, 3]) and np.isfinite(prof[3, 0]) and np.isinf(prof[0, 2])


def test_the_profiles_are_the_documented_shapes():
    r = np.array([0.0, 0.3, 0.6, 1.0, 2.5])
    ball = Tool("ball", 2.0)
    np.testing.assert_allclose(ball.profile(r), [0.0, 1 - math.sqrt(0.91), 0.2, 1.0, 1.0])
    np.testing.assert_array_equal(Tool("flat", 2.0).profile(r), np.zeros(5))
    for angle, slope in ((90.0, 1.0), (60.0, math.sqrt(3)), (120.0, 1 / math.sqrt(3))):
        v = Tool("vbit", 2.0, angle)
        assert v.slope == pytest.approx(slope, rel=1e-12)
        np.testing.assert_allclose(v.profile(r), slope * np.minimum(r, 1.0), rtol=1e-12)
        assert v.height() == pytest.approx(slope)
    assert ball.height() == 1.0 and Tool("flat", 3.0).height() == 0.0
    assert ball.profile(-0.6) == pytest.approx(0.2) and ball.radius == 1.0
    assert Tool("ball", 1.0).slope == 0.0 and Tool("flat", 1.0).slope == 0.0
    assert Tool("vbit", 1.0, 1e-12).slope == MAX_SLOPE  # a needle: the cap
    assert Tool("vbit", 2.0).angle_deg == 60.0  # the default V (docs/nodes.md)


@pytest.mark.parametrize("args,words", [
    (("drill", 1.0), "unknown tool 'drill'"),
    (("ball", 0.0), "a tool's diameter must be a positive number, got 0.0"),
    (("flat", -1.0), "positive number, got -1.0"),
    (("ball", math.inf), "positive number, got inf"),
    (("vbit", 1.0, 0.0), "strictly between 0 and 180 degrees, got 0.0"),
    (("vbit", 1.0, 180.0), "strictly between 0 and 180 degrees, got 180.0"),
])
def test_a_bad_tool_is_refused_with_a_one_line_message(args, words):
    with pytest.raises(ValueError) as e:
        Tool(*args)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_a_tool_once_made_cannot_be_changed():
    import dataclasses

    tool = Tool("ball", 0.5)  # a small tool is fine
    with pytest.raises(dataclasses.FrozenInstanceError):
        tool.diameter_mm = -1.0
    assert Tool("flat", 0.2, 30.0).code == 1 and Tool("vbit", 0.2, 30.0).code == 2
    assert {Tool("ball", 0.5): 1}[Tool("ball", 0.5)] == 1  # equal tools are one key


# -- the surface and the morphology's edges -------------------------------------------------

def test_the_surface_is_a_vertex_a_pixel_centre_and_a_ring_on_the_edge():
    import dataclasses

    t = np.arange(12.0).reshape(3, 4) ** 1.5
    s = relief_surface(t, 0.5)
    np.testing.assert_array_equal(s.xs, [0.0, 0.25, 0.75, 1.25, 1.75, 2.0])
    np.testing.assert_array_equal(s.vs, [0.0, 0.25, 0.75, 1.25, 1.5])
    np.testing.assert_array_equal(s.z[1:-1, 1:-1], t)
    np.testing.assert_array_equal(s.z, np.pad(t, 1, mode="edge"))
    assert (s.width_mm, s.height_mm, s.spacing) == (2.0, 1.5, 0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.z = t  # the cells' bounds are those of these heights


def test_offsets_just_within_the_surface_s_range_still_win():
    """The kernels leave out the offsets whose profile exceeds the surface's range: one just
    within it still lifts the tip at a point next to the lowest (a spike a little higher than
    the profile between them)."""
    from nodes.carve.morphology import tip_heights

    # a V-bit's spike over a millimetre high (the relative slack), a small ball's under a
    # tenth (the absolute one)
    for tool, s, off, rise in ((Tool("vbit", 2.0, 60.0), 0.25, 3, 5e-6),
                               (Tool("ball", 0.5), 0.1, 1, 0.0)):
        f = float(tool.profile(off * s))
        height = f * (1 + rise) if rise else f + 2e-7
        t = np.zeros((9, 9), np.float32)
        t[4, 4 + off] = height
        tips = tip_heights(t, s, tool)
        fp, st = structure(tool, s)
        ref = ndimage.grey_dilation(t, footprint=fp, structure=st, mode="constant",
                                    cval=-np.inf)
        assert tips[4, 4] > 0 and ref[4, 4] > 0
        np.testing.assert_allclose(tips, ref, rtol=0, atol=2e-8)


def test_the_sweep_of_the_tips_alone_and_above_a_floor():
    from nodes.carve.morphology import swept, tip_heights

    t = field((12, 15), seed=2).astype(np.float32)
    tool, s = Tool("ball", 0.9), 0.1
    tips = tip_heights(t, s, tool)
    fp, st = structure(tool, s)
    ref = ndimage.grey_erosion(tips, footprint=fp, structure=st, mode="constant", cval=np.inf)
    ulp = float(np.spacing(np.float32(np.abs(t).max())))
    np.testing.assert_allclose(swept(tips, s, tool), ref, rtol=0, atol=2 * ulp)
    floor = np.full(t.shape, float(np.median(ref)), np.float32)
    np.testing.assert_allclose(swept(tips, s, tool, floor=floor), np.maximum(ref, floor),
                               rtol=0, atol=2 * ulp)


def test_the_morphology_refuses_what_is_not_a_finite_picture():
    from nodes.carve.morphology import closing, swept

    tool = Tool("ball", 0.5)
    for bad in (np.zeros(5), np.zeros((0, 3)), np.zeros((2, 3, 1))):
        with pytest.raises(ValueError, match="surface must be a non-empty H x W array"):
            closing(bad, 0.1, tool)
    with pytest.raises(ValueError, match="surface holds non-finite values"):
        closing(np.array([[1.0, np.nan]]), 0.1, tool)
    with pytest.raises(ValueError, match=r"floor is \(2, 2\), tips \(2, 3\)"):
        swept(np.zeros((2, 3)), 0.1, tool, floor=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="tips holds non-finite values"):
        swept(np.full((2, 3), np.inf), 0.1, tool)
    np.testing.assert_array_equal(closing(np.full((1, 1), 2.0), 0.1, tool), [[2.0]])
