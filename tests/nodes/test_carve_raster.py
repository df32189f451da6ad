"""The raster toolpaths (nodes/carve/toolpath.py) piece by piece: the lines and their samples,
the refinement beside bends, the edge moves, the merging, the splitting of moves that cut into a
vertex, roughing's levels and heights, the documented defaults and refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from nodes.carve.dropcutter import clearance, drop_cutter, relief_surface
from nodes.carve.toolpath import (CLEAR_MM, FEED, PLUNGE, RAPID, REFINE_LEVELS, _clear,
                                  _drop_lines, _link, finishing, merge, program, raster,
                                  roughing)
from nodes.carve.tools import Tool


def bumps(shape=(16, 22), seed=12, amp=1.0):
    rng = np.random.default_rng(seed)
    z = ndimage.gaussian_filter(rng.normal(size=shape), 2.0)
    return 3.0 + amp * z / np.abs(z).max()


@pytest.mark.parametrize("direction", ["x", "y"])
@pytest.mark.parametrize("width,height,step,sample", [(5.5, 4.0, 0.5, 0.25),
                                                      (5.0, 3.1, 0.7, 0.3)])
def test_the_raster_s_lines_run_back_and_forth_edge_to_edge(direction, width, height, step,
                                                            sample):
    lines = raster(width, height, direction, step, sample)
    along, across = (width, height) if direction == "x" else (height, width)
    n_lines = math.ceil(across / step - 1e-9) + 1  # 4 / 0.5 = 8 steps: 9 lines
    n_samples = math.ceil(along / sample - 1e-9) + 1
    assert len(lines) == n_lines
    a, c = (0, 1) if direction == "x" else (1, 0)  # the coordinate along, the one across
    np.testing.assert_allclose([line[0, c] for line in lines], np.linspace(0, across, n_lines))
    for k, line in enumerate(lines):
        assert line.shape == (n_samples, 2) and np.all(line[:, c] == line[0, c])
        s = line[:, a] if k % 2 == 0 else line[::-1, a]  # forward, then back
        assert s[0] == 0.0 and s[-1] == along
        gaps = np.diff(s)
        assert np.all(gaps > 0) and np.allclose(gaps, gaps[0]) and gaps[0] <= sample + 1e-12
        if k:
            np.testing.assert_array_equal(line[0, a], lines[k - 1][-1, a])  # across from it
    with pytest.raises(ValueError, match="direction must be x or y, got 'xy'"):
        raster(width, height, "xy", step, sample)


def test_an_edge_move_is_sampled_evenly_from_end_to_end():
    got = _link(np.array([5.0, 1.0]), np.array([5.0, 2.0]), 0.3)
    np.testing.assert_allclose(got, [[5.0, 1.0], [5.0, 1.25], [5.0, 1.5], [5.0, 1.75],
                                     [5.0, 2.0]])
    one = _link(np.array([0.0, 0.0, 9.0]), np.array([0.3, 0.4, 9.0]), 0.5)
    np.testing.assert_allclose(one, [[0.0, 0.0], [0.3, 0.4]])


def test_the_refinement_follows_a_step_down_to_a_64th_of_a_sample():
    """Over a step, every segment is halved until its midpoint lies within merge_mm of the
    chord, or it is 1/64 of a sample long; the smooth parts stay as they were sampled."""
    t = np.full((8, 40), 2.0)
    t[:, 20:] = 3.0  # a step across the line
    surface = relief_surface(t, 0.25)
    tool = Tool("ball", 1.0)

    def height(xy):
        return drop_cutter(surface, tool, xy[:, 0], xy[:, 1])

    x = np.linspace(0.0, 10.0, 41)
    line = np.column_stack([x, np.full_like(x, 1.0)])
    flat = np.column_stack([x, np.full_like(x, 1.0)])
    got, same = _drop_lines(height, [line, flat[::-1]], 0.002)
    assert np.all(np.diff(got[:, 0]) > 0) and len(got) > 41 and len(same) == len(got)
    np.testing.assert_array_equal(got[:, 2], height(got[:, :2]))
    assert set(np.round(x, 12)) <= set(np.round(got[:, 0], 12))  # the samples stay
    mid = 0.5 * (got[1:] + got[:-1])
    off = np.abs(height(mid[:, :2]) - mid[:, 2])
    short = np.diff(got[:, 0]) <= 0.25 / 2 ** REFINE_LEVELS + 1e-12
    assert np.all((off <= 0.002) | short)
    far = (got[:-1, 0] > 6.0) | (got[1:, 0] < 4.0)  # beyond the tool's reach of the step
    assert not (np.diff(got[:, 0])[far] < 0.25 - 1e-9).any()


def test_merge_keeps_two_points_of_a_straight_line():
    pts = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 2.0], [2.0, 0.0, 3.0]])
    np.testing.assert_array_equal(merge(pts, 0.002), pts[[0, 2]])
    np.testing.assert_array_equal(merge(pts[:2], 0.002), pts[:2])


def test_moves_through_two_spikes_are_split_until_none_cuts_in():
    t = np.full((9, 17), 2.0)
    t[4, 4] = t[4, 12] = 3.0  # spikes at x = 1.125 and 3.125 mm, y = 1.125
    surface = relief_surface(t, 0.25)
    tool = Tool("ball", 1.0)

    def height(xy):
        return drop_cutter(surface, tool, xy[:, 0], xy[:, 1])

    pts = np.array([[0.1, 1.125, 2.0], [2.125, 1.125, 2.0], [4.2, 1.125, 2.0]])
    out = _clear(surface, tool, pts, height, surface.z)
    excess, _ = clearance(surface, tool, out[:-1], out[1:])
    assert excess.max() <= CLEAR_MM and len(out) > 5
    assert np.all(np.diff(out[:, 0]) > 0) and np.all(out[:, 1] == 1.125)
    assert {0.1, 2.125, 4.2} <= set(out[:, 0])


def test_the_documented_defaults():
    t = bumps()
    surface = relief_surface(t, 0.25)
    tool = Tool("ball", 1.5)
    top = float(t.max())
    base = finishing(surface, tool, stepover_mm=1.0, top_mm=top)
    spelled = finishing(surface, tool, direction="x", stepover_mm=1.0, sample_mm=0.25,
                        merge_mm=0.002, top_mm=top, safe_mm=5.0, feed_mm_min=1000.0,
                        plunge_mm_min=300.0, spindle_rpm=12000.0)
    np.testing.assert_array_equal(base.points, spelled.points)
    assert (base.safe_mm, base.feed_mm_min, base.plunge_mm_min, base.spindle_rpm) == (
        5.0, 1000.0, 300.0, 12000.0)
    rough = roughing(surface, 2.0, stepdown_mm=0.5, allowance_mm=0.2, top_mm=top)
    rough_spelled = roughing(surface, 2.0, stepdown_mm=0.5, allowance_mm=0.2, top_mm=top,
                             stepover_mm=0.8, direction="x", sample_mm=0.25, merge_mm=0.002,
                             safe_mm=5.0, feed_mm_min=1000.0, plunge_mm_min=300.0,
                             spindle_rpm=12000.0)
    np.testing.assert_array_equal(rough.points, rough_spelled.points)
    assert (rough.safe_mm, rough.feed_mm_min, rough.plunge_mm_min, rough.spindle_rpm) == (
        5.0, 1000.0, 300.0, 12000.0)
    prog = program(t, 0.25, tool, stepover_mm=1.0)
    prog_spelled = program(t, 0.25, tool, stepover_mm=1.0, direction="x", sample_mm=0.25,
                           merge_mm=0.002, rough_tool_mm=0.0, safe_mm=5.0, feed_mm_min=1000.0,
                           plunge_mm_min=300.0, spindle_rpm=12000.0, rapid_mm_min=5000.0,
                           top_mm=top)
    assert len(prog.paths) == 1 and prog.summary == prog_spelled.summary
    np.testing.assert_array_equal(prog.paths[0].points, prog_spelled.paths[0].points)
    rough_default = program(t, 0.25, tool, stepover_mm=1.0, rough_tool_mm=2.0)
    rough_default_spelled = program(t, 0.25, tool, stepover_mm=1.0, rough_tool_mm=2.0,
                                    stepdown_mm=1.0, allowance_mm=0.3)
    np.testing.assert_array_equal(rough_default.paths[0].points,
                                  rough_default_spelled.paths[0].points)


def test_bad_directions_and_stepdowns_are_refused():
    surface = relief_surface(bumps(), 0.25)
    with pytest.raises(ValueError, match="direction must be one of x, y, both, got 'z'"):
        finishing(surface, Tool("ball", 1.0), direction="z", stepover_mm=1.0, top_mm=4.0)
    with pytest.raises(ValueError, match="roughing runs along x or y, got 'both'"):
        roughing(surface, 2.0, stepdown_mm=1.0, allowance_mm=0.2, top_mm=4.0,
                 direction="both")
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="stepdown_mm must be > 0"):
            roughing(surface, 2.0, stepdown_mm=bad, allowance_mm=0.2, top_mm=4.0)


@pytest.mark.parametrize("direction", ["x", "y"])
def test_roughing_cuts_each_level_down_to_the_allowance_above_the_reach_of_a_wider_mill(
        direction):
    """Every cutting point is the lower of its level and the drop-cutter of a flat mill two
    allowances wider raised by the allowance (never above the stock's top); the levels step
    down from the top to the lowest such height; each level is one raster of the lines 40% of
    the mill apart, along the finishing's direction."""
    t = bumps((20, 26), seed=3, amp=1.2)
    s, mill, allowance, stepdown = 0.25, 0.9, 0.2, 0.7
    top = float(t.max()) + 0.3
    prog = program(t, s, Tool("ball", 1.0), stepover_mm=1.0, direction=direction,
                   rough_tool_mm=mill, stepdown_mm=stepdown, allowance_mm=allowance,
                   top_mm=top)
    rough = prog.paths[0]
    assert rough.name == "roughing" and rough.tool == Tool("flat", mill)
    surface = relief_surface(t, s)
    reach = Tool("flat", mill + 2 * allowance)
    pts, mv = rough.points, rough.moves
    assert len(pts) == len(mv) and mv[0] == RAPID and mv[1] == PLUNGE
    assert mv[-1] == FEED and pts[-1, 2] == top + 5.0
    cutting = pts[(mv != RAPID) & (pts[:, 2] < top + 5.0)]
    above = np.minimum(drop_cutter(surface, reach, cutting[:, 0], cutting[:, 1]) + allowance,
                       top)
    W, H = 26 * s, 20 * s
    lines = raster(W, H, direction, 0.4 * mill, s)
    samples = np.concatenate(lines)
    lowest = float(drop_cutter(surface, reach, samples[:, 0], samples[:, 1]).min()) + allowance
    n_levels = math.ceil((top - lowest) / stepdown - 1e-9)
    levels = np.maximum(top - stepdown * np.arange(1, n_levels + 1), lowest)
    assert rough.levels == n_levels and rough.passes == n_levels * len(lines)
    on_level = np.isclose(cutting[:, 2:3], levels[None], rtol=0, atol=1e-12).any(axis=1)
    assert np.all(cutting[:, 2] >= above - 1e-12)
    assert np.all(on_level | (np.abs(cutting[:, 2] - above) <= 1e-12))
    assert on_level.any() and (~on_level).any()
    # the raster's lines: along the finishing's direction (or the plate's edges)
    c = 1 if direction == "x" else 0
    across = np.linspace(0.0, H if direction == "x" else W, len(lines))
    edge = np.isin(cutting[:, 1 - c], [0.0, W if direction == "x" else H])
    assert np.all(np.isclose(cutting[:, c:c + 1], across[None], atol=1e-12).any(1) | edge)
    # the moves clear the allowance: nothing cut below the surface plus the allowance
    a, b = rough.cutting()
    excess, _ = clearance(surface, rough.tool, a, b, np.minimum(surface.z + allowance, top))
    assert excess.max() <= CLEAR_MM
