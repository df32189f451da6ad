"""The carve node and the carving core (nodes/carve): what a tool leaves, drop-cutter against
OpenCAMLib, G-code read back by a parser we did not write."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from graph.errors import InputDataError
from graph.node import Out, declare
from graph.types import Table
from nodes.carve.dropcutter import clearance, drop_cutter, relief_surface, sweep_segments
from nodes.carve.gcode import gcode
from nodes.carve.morphology import closing, closing_at, swept, tip_heights
from nodes.carve.reach import PRECISION, ball_bracket, target_mm
from nodes.carve.toolpath import CLEAR_MM, FEED, PLUNGE, RAPID, merge, program
from nodes.carve.tools import Tool, structure
from nodes.mesh import map_heights
from tests.helpers import run_cli, write_recipe
from tests.nodes._run import run_node

TOOLS = [Tool("ball", 1.0), Tool("flat", 0.7), Tool("vbit", 1.2, 60.0), Tool("vbit", 0.9, 120.0)]


def rough_surface(shape, seed, sigma=2.0, amp=2.0):
    rng = np.random.default_rng(seed)
    z = ndimage.gaussian_filter(rng.normal(size=shape), sigma)
    return (3.0 + amp * z / np.abs(z).max()).astype(np.float32)


def scipy_carve(t, spacing, tool):
    """scipy's closing with the tool's disc as a non-flat structuring element, the tool's
    centre kept over the picture (nothing beyond it)."""
    fp, st = structure(tool, spacing)
    tips = ndimage.grey_dilation(t, footprint=fp, structure=st, mode="constant", cval=-np.inf)
    return ndimage.grey_erosion(tips, footprint=fp, structure=st, mode="constant", cval=np.inf)


def groove(width_px=401, rows=9, spacing=0.01, slope=1.0, half_mm=1.0):
    """A V groove along y, ``half_mm`` wide each side of its centre column, 2 mm above the bed
    at its bottom, a flat top beside it."""
    x = (np.arange(width_px) - width_px // 2) * spacing
    row = 2.0 + np.where(np.abs(x) <= half_mm, slope * np.abs(x), slope * half_mm)
    return np.tile(row, (rows, 1)), x


# -- the closing ------------------------------------------------------------------------------

def test_a_ball_in_a_v_groove_leaves_the_analytic_residual():
    """A ball of radius R in a V of wall angle theta rests with its centre R / cos(theta)
    above the groove's bottom, touching the walls R sin(theta) off the axis; between the
    contacts it leaves its own arc above the V."""
    t, x = groove()
    rad, slope = 0.5, 1.0
    theta = math.atan(slope)
    left = (closing(t, 0.01, Tool("ball", 2 * rad)) - t.astype(np.float32))[4]
    centre = rad / math.cos(theta)
    inside = np.abs(x) < rad * math.sin(theta)
    expect = np.where(inside, centre - np.sqrt(np.clip(rad ** 2 - x ** 2, 0, None))
                      - slope * np.abs(x), 0.0)
    assert left.max() == pytest.approx(rad * (1 / math.cos(theta) - 1), abs=1e-4)
    np.testing.assert_allclose(left, expect, atol=1e-4)


def test_a_flat_end_mill_leaves_a_step_and_cannot_enter_a_narrower_slot():
    s = 0.05
    x = np.arange(200) * s
    step = np.tile(np.where(x < 5.0, 3.0, 2.0), (40, 1))
    mill = Tool("flat", 1.0)
    np.testing.assert_array_equal(closing(step, s, mill), step.astype(np.float32))
    slot = np.tile(np.where(np.abs(x - 5.0) < 0.4, 2.0, 3.0), (40, 1))  # 0.75 mm < 1 mm wide
    cut = closing(slot, s, mill)
    np.testing.assert_array_equal(cut, np.full(slot.shape, 3.0, np.float32))
    wide = np.tile(np.where(np.abs(x - 5.0) < 0.8, 2.0, 3.0), (40, 1))  # 1.55 mm: it enters
    np.testing.assert_array_equal(closing(wide, s, mill), wide.astype(np.float32))


@pytest.mark.parametrize("diameter", [1.0, 2.0, 4.0])
def test_a_bowl_wider_than_the_ball_is_left_as_it_is(diameter):
    """A spherical bowl of radius 3 mm (sampled every 0.02 mm) fits every ball of smaller
    radius: nothing is left but the sampling's rounding."""
    s, n = 0.02, 201
    yy, xx = (np.mgrid[0:n, 0:n] - n // 2) * s
    r = np.hypot(xx, yy)
    bowl = np.where(r < 1.5, 3 - np.sqrt(9 - r ** 2), 3 - np.sqrt(9 - 1.5 ** 2)) + 2
    left = closing(bowl, s, Tool("ball", diameter)) - bowl.astype(np.float32)
    assert left.min() >= 0 and left.max() < 5e-4


@pytest.mark.parametrize("tool", TOOLS, ids=lambda t: f"{t.kind}{t.diameter_mm:g}")
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_closing_is_scipy_grey_closing_and_never_below_the_target(tool, seed):
    s = 0.1
    t = rough_surface((53, 71), seed)
    cut = closing(t, s, tool)
    assert cut.dtype == np.float32 and np.all(cut >= t)
    ref = scipy_carve(t, s, tool)
    ulp = float(np.spacing(np.float32(np.abs(t).max())))
    np.testing.assert_allclose(cut, np.maximum(ref, t), rtol=0, atol=2 * ulp)
    # away from the border it is grey_closing itself
    fp, st = structure(tool, s)
    p = fp.shape[0] // 2
    plain = ndimage.grey_closing(t, footprint=fp, structure=st)
    inner = (slice(2 * p, -2 * p or None),) * 2
    np.testing.assert_allclose(cut[inner], np.maximum(plain, t)[inner], rtol=0, atol=2 * ulp)
    # the two halves on their own
    np.testing.assert_allclose(swept(tip_heights(t, s, tool), s, tool, floor=t), cut, rtol=0,
                               atol=0)


@pytest.mark.parametrize("width", [1, 3, 63, 64, 65, 129])
def test_the_closing_is_scipy_s_across_the_kernels_segments_of_columns(width):
    """The kernels take an output row in segments of 64 columns: a picture one column either
    side of a segment's end, or narrower than the tool's radius (offsets wider than the whole
    row), is closed as scipy closes it; the drop-cutter (the tips) and the closing at a few
    points too."""
    s = 0.1
    t = rough_surface((9, width + 4), width, sigma=1.0)[:, 2:-2]
    t[4, -1] += 1.0  # a spike in the last column
    t[2, 0] -= 1.0  # a pit in the first
    ulp = float(np.spacing(np.float32(np.abs(t).max())))
    where = np.zeros(t.shape, bool)
    where[::3, ::7] = True
    where[:, -1] = True
    for tool in (Tool("ball", 0.9), Tool("vbit", 0.5, 90.0)):
        fp, st = structure(tool, s)
        tips = ndimage.grey_dilation(t, footprint=fp, structure=st, mode="constant",
                                     cval=-np.inf)
        np.testing.assert_allclose(tip_heights(t, s, tool), tips, rtol=0, atol=2 * ulp)
        cut = closing(t, s, tool)
        np.testing.assert_allclose(cut, np.maximum(scipy_carve(t, s, tool), t), rtol=0,
                                   atol=2 * ulp)
        np.testing.assert_array_equal(closing_at(t, where, s, tool)[where], cut[where])


@pytest.mark.parametrize("tool", TOOLS, ids=lambda t: f"{t.kind}{t.diameter_mm:g}")
def test_the_closing_is_idempotent(tool):
    t = rough_surface((47, 60), 5, sigma=1.5)
    once = closing(t, 0.1, tool)
    twice = closing(once, 0.1, tool)
    ulp = float(np.spacing(np.float32(np.abs(t).max())))
    np.testing.assert_allclose(twice, once, rtol=0, atol=2 * ulp)


def test_the_closing_at_some_points_is_the_closing_there():
    t = rough_surface((60, 90), 7)
    where = np.random.default_rng(0).random(t.shape) < 0.02
    tool = Tool("ball", 1.3)
    full = closing(t, 0.1, tool)
    part = closing_at(t, where, 0.1, tool)
    np.testing.assert_array_equal(part[where], full[where])


def test_the_smallest_ball_leaves_the_tolerance_and_a_slightly_larger_one_more():
    """On the groove the largest ball leaving at most tol at the bottom has R (1 / cos(theta)
    - 1) = tol; the search brackets it."""
    t, _ = groove(rows=64)
    fg = np.ones(t.shape, bool)
    tol = 0.05
    lo, hi = ball_bracket(t, fg, 0.01, tol)
    assert hi - lo <= PRECISION * hi
    analytic = 2 * tol / (1 / math.cos(math.atan(1.0)) - 1)
    assert lo == pytest.approx(analytic, abs=0.01)
    t32 = t.astype(np.float32)
    assert (closing(t, 0.01, Tool("ball", lo)) - t32).max() <= tol
    assert (closing(t, 0.01, Tool("ball", hi)) - t32).max() > tol
    assert (closing(t, 0.01, Tool("ball", lo * (1 + 2 * PRECISION))) - t32).max() > tol


def test_the_ball_search_doubles_from_two_pixels_then_halves_the_bracket(monkeypatch):
    """The search of the module's docstring: whole closings of balls 2, 4, 8... pixels wide
    until one leaves too much, then closings at the points the last failing ball left too much
    at only, each of the ball halfway between the last that passed and the last that failed."""
    from nodes.carve import reach

    s, tol = 0.02, 0.05
    t, _ = groove(width_px=61, rows=20, spacing=s, half_mm=0.6)
    t32 = t.astype(np.float32)
    tried = []  # (diameter, the points looked at or None for all, where it left too much)

    def whole(surface, spacing, tool):
        cut = closing(surface, spacing, tool)
        tried.append((tool.diameter_mm, None, (cut - t32) > tol))
        return cut

    def some(surface, where, spacing, tool):
        cut = closing_at(surface, where, spacing, tool)
        tried.append((tool.diameter_mm, where.copy(), where & ((cut - t32) > tol)))
        return cut

    monkeypatch.setattr(reach, "closing", whole)
    monkeypatch.setattr(reach, "closing_at", some)
    lo, hi = ball_bracket(t, np.ones(t.shape, bool), s, tol)
    first = [d for d, where, _ in tried if where is None]
    assert first == [2 * s * 2 ** k for k in range(len(first))] and len(first) == 4
    passed, failed, bad = first[-2], first[-1], tried[len(first) - 1][2]
    assert not tried[len(first) - 2][2].any() and bad.any()
    for d, where, left in tried[len(first):]:
        assert where is not None and np.array_equal(where, bad)  # the last failure's points
        assert failed - passed > PRECISION * failed  # halved only while wider than that
        assert d == 0.5 * (passed + failed)
        if left.any():
            failed, bad = d, left
        else:
            passed = d
    assert (lo, hi) == (passed, failed) and hi - lo <= PRECISION * hi
    # a relief every ball finishes: the doublings up to the largest ball tried
    tried.clear()
    plane = np.full((20, 30), 3.0)
    t32 = plane.astype(np.float32)
    assert ball_bracket(plane, np.ones(plane.shape, bool), 0.5, tol) == (10.0, None)
    assert [d for d, _, _ in tried] == [1.0, 2.0, 4.0, 8.0, 10.0]
    # no foreground: the largest ball, and no closing at all
    tried.clear()
    assert ball_bracket(plane, np.zeros(plane.shape, bool), 0.5, tol) == (10.0, None)
    assert tried == []


# -- the node ---------------------------------------------------------------------------------

def test_the_node_maps_heights_as_the_mesh_node_and_reports_one_row():
    rng = np.random.default_rng(3)
    h = ndimage.gaussian_filter(rng.normal(size=(40, 64)), 2).astype(np.float32) * 30
    mask = np.zeros(h.shape, bool)
    mask[5:35, 8:56] = True
    h[~mask] = np.nan  # the background may hold anything, as in the mesh node
    out = run_node("carve", {"height": h, "mask": mask}, width_mm=32.0, depth_mm=4.0,
                   base_mm=1.5, tool="ball", tool_mm=2.0)
    target = map_heights(np.where(mask, h, 0.0), 1.5, 4.0).astype(np.float32)
    assert out["cut"].dtype == np.float32 and out["cut"].shape == h.shape
    np.testing.assert_array_equal(out["cut"], closing(target, 0.5, Tool("ball", 2.0)))
    np.testing.assert_array_equal(out["left"], out["cut"] - target)
    assert out["left"].min() >= 0
    table = out["table"]
    assert isinstance(table, Table)
    assert table.columns == ("max_left_mm", "mean_left_mm", "area_left_pct",
                             "smallest_tool_mm")
    (mx, mean, pct, smallest), = table.rows
    fg_left = out["left"][mask]
    assert mx == pytest.approx(float(fg_left.max()))
    assert mean == pytest.approx(float(fg_left.mean()), rel=1e-6)
    assert pct == pytest.approx(100 * float((fg_left > 0.05).mean()))
    assert 0 < smallest <= 20.0
    lo, hi = ball_bracket(target, mask, 0.5, 0.05)
    assert smallest == lo


def test_target_refuses_non_finite_heights_on_the_foreground():
    h = np.zeros((10, 12), np.float32)
    h[3, 4] = np.inf
    with pytest.raises(InputDataError) as e:
        target_mm(h, None, 10.0, 5.0, 2.0)
    assert e.value.field == "height" and "row 3, column 4" in str(e.value)
    with pytest.raises(InputDataError) as e:
        run_node("carve", {"height": np.full((8, 8), np.nan, np.float32)}, width_mm=8.0)
    assert e.value.field == "height" and "\n" not in str(e.value)


@declare("_holes", version="1", outputs=[Out("height", "height")])
def _holes_node(ctx):
    """A height field with a hole (NaN) and an infinite spike in it."""
    h = np.zeros((24, 32), np.float32)
    h[5, 7], h[9, 9] = np.nan, np.inf
    return h


def non_finite_error(tmp_path, node: str, output: str) -> str:
    """The error of a run feeding ``_holes`` (a NaN and an infinity) into ``node`` (the YAML
    of node ``c``'s entry), written as ``output``."""
    from graph import api
    from graph.errors import UserError
    from graph.registry import Registry, default_registry

    base = default_registry()
    registry = Registry(list(base.specs.values()) + [_holes_node.spec],
                        list(base.writers.values()))
    recipe = write_recipe(tmp_path, f"""
        version: 1
        nodes:
          h: {{type: _holes}}
          c: {node}
        outputs:
          {output}
        """)
    with pytest.raises(UserError) as e:
        api.run(recipe, registry=registry, no_cache=True)
    return str(e.value)


def test_non_finite_heights_are_a_one_line_error_naming_node_and_field(tmp_path):
    text = non_finite_error(tmp_path, "{type: carve, in: {height: h}, params: {width_mm: 16}}",
                            "t.csv: c.table")
    assert "\n" not in text and "node 'c'" in text and "in.height" in text
    assert "non-finite" in text and "row 5, column 7" in text


def test_a_tool_taller_than_the_plate_is_refused_when_run():
    with pytest.raises(InputDataError) as e:
        run_node("carve", {"height": np.zeros((4, 40), np.float32)}, width_mm=40.0,
                 tool_mm=5.0)
    assert e.value.field == "tool_mm" and "height" in str(e.value)


NODE = """
version: 1
nodes:
  s: {{type: sample, params: {{name: torus, size: 32}}}}
  c: {{type: carve, in: {{height: s.height, mask: s.mask}}, params: {{{p}}}}}
outputs:
  t.csv: c.table
"""


@pytest.mark.parametrize("params,field", [
    ("width_mm: 20, tool_mm: 25", "tool_mm"),
    ("tool: vbit, angle_deg: 180", "angle_deg"),
    ("tool: vbit, angle_deg: 0", "angle_deg"),
])
def test_bad_params_are_one_line_errors_with_exit_code_2(tmp_path, capsys, params, field):
    recipe = write_recipe(tmp_path, NODE.format(p=params))
    for command in (["validate", recipe], ["run", recipe, "--out", tmp_path / "out",
                                           "--no-cache", "-q"]):
        code, _, err = run_cli(command, capsys)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
        assert "node 'c'" in lines[0] and field in lines[0] and "Traceback" not in err


def test_a_recipe_writes_the_cut_and_the_table(tmp_path, capsys):
    recipe = write_recipe(tmp_path, NODE.format(p="width_mm: 16, tool_mm: 1.5")
                          + "  cut.npy: c.cut\n  left.exr: c.left\n  cut.png: c.cut\n")
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / "out", "--no-cache", "-q"],
                           capsys)
    assert code == 0, err
    cut = np.load(tmp_path / "out" / "cut.npy")
    assert cut.dtype == np.float32 and cut.min() >= 2.0 - 1e-6
    text = (tmp_path / "out" / "t.csv").read_text().splitlines()
    assert text[0] == "max_left_mm,mean_left_mm,area_left_pct,smallest_tool_mm"


def test_carve_s_figures_are_those_of_the_material_left_on_the_foreground():
    from nodes.carve.reach import carve, smallest_ball

    t = rough_surface((30, 40), 11)
    fg = np.zeros(t.shape, bool)
    fg[3:25, 5:33] = True
    tool = Tool("ball", 1.2)
    got = carve(t, fg, 0.1, tool, 0.02)  # searching by default
    cut = closing(t, 0.1, tool)
    np.testing.assert_array_equal(got.cut, cut)
    np.testing.assert_array_equal(got.left, cut - t)
    left = (cut - t)[fg].astype(np.float64)
    assert got.max_left_mm == left.max() > 0.02
    assert got.mean_left_mm == pytest.approx(left.mean(), rel=1e-9)
    assert got.area_left_pct == pytest.approx(100.0 * np.mean(left > 0.02), rel=1e-12)
    assert got.smallest_tool_mm == smallest_ball(t, fg, 0.1, 0.02) > 0
    # tolerance 0: every point left above the target counts, none of those it fits
    zero = carve(t, fg, 0.1, tool, 0.0, search=False)
    assert zero.area_left_pct == pytest.approx(100.0 * np.mean(left > 0))
    assert 0 < zero.area_left_pct < 100
    assert math.isnan(zero.smallest_tool_mm)
    # one pixel of foreground: its own figures
    one = np.zeros(t.shape, bool)
    one[10, 12] = True
    single = carve(t, one, 0.1, tool, 0.0, search=False)
    assert single.mean_left_mm == pytest.approx(float(cut[10, 12] - t[10, 12]), rel=1e-6)
    assert single.max_left_mm == single.mean_left_mm
    # no foreground: nothing left, nothing counted
    none = carve(t, np.zeros(t.shape, bool), 0.1, tool, 0.02, search=False)
    assert (none.max_left_mm, none.mean_left_mm, none.area_left_pct) == (0.0, 0.0, 0.0)


def test_a_pit_no_ball_of_two_pixels_enters_brackets_the_smallest_ball_below_it():
    """A one-pixel pit deeper than a pixel's radius: a ball two pixels across leaves it, one
    less than that touches the pit's pixel alone and leaves nothing."""
    s = 0.1
    t = np.full((12, 14), 3.0)
    t[6, 7] = 2.0
    lo, hi = ball_bracket(t, np.ones(t.shape, bool), s, 0.01)
    assert hi == 2 * s and 0 < hi - lo <= PRECISION * hi


def test_heights_too_far_apart_to_place_in_mm_are_refused():
    h = np.array([[-1e308, 0.0], [1e308, 1.0]])
    with pytest.raises(InputDataError) as e, np.errstate(all="ignore"):
        target_mm(h, None, 10.0, 5.0, 2.0)
    assert e.value.field == "height" and "range is too large" in str(e.value)


def test_the_largest_ball_searched_is_the_shorter_side_and_128_pixels():
    from nodes.carve.reach import largest_ball

    assert largest_ball((300, 400), 0.1) == pytest.approx(12.8)  # 128 pixels across
    assert largest_ball((50, 400), 0.1) == pytest.approx(5.0)  # the plate's height
    assert largest_ball((400, 70), 0.1) == pytest.approx(7.0)  # its width
    # a plane every ball finishes, even at tolerance 0: the largest ball, no failing one
    plane = np.full((140, 150), 2.5)
    fg = np.ones(plane.shape, bool)
    assert ball_bracket(plane, fg, 1.0, 0.0) == (128.0, None)
    assert ball_bracket(plane[:20], fg[:20], 1.0, 0.0) == (20.0, None)


def test_a_tool_as_wide_as_the_plate_fits_and_a_wider_one_is_refused():
    from nodes.carve.reach import check_tool

    check_tool(Tool("ball", 4.0), (8, 10), 0.5)  # 4 mm by 5 mm: it fits, just
    with pytest.raises(InputDataError) as e:
        check_tool(Tool("ball", 4.001), (8, 10), 0.5)
    assert e.value.field == "tool_mm" and "plate's height (4 mm)" in str(e.value)
    with pytest.raises(InputDataError) as e:
        check_tool(Tool("flat", 5.5), (20, 10), 0.5, field="rough_tool_mm")
    assert e.value.field == "rough_tool_mm" and "plate's width (5 mm)" in str(e.value)


# -- drop-cutter and toolpaths ----------------------------------------------------------------

def relief(seed=0, shape=(40, 56), spacing=0.25):
    rng = np.random.default_rng(seed)
    z = ndimage.gaussian_filter(rng.normal(size=shape), 2.5) * 40
    z[:, 20:23] -= 3.0  # a narrow groove the tool cannot follow
    return z.astype(np.float32), spacing


def stl_of(z, spacing, path):
    """The relief as the mesh node makes it, written by the project's STL writer."""
    from graph.registry import default_registry
    from nodes.mesh import relief_mesh

    solid = relief_mesh(z, width_mm=z.shape[1] * spacing, depth_mm=5.0, base_mm=2.0)
    default_registry().writer_for("mesh", "stl").func(str(path), solid, {})
    return path


def ocl_drop(stl, cutter, xy):
    ocl = pytest.importorskip("opencamlib")
    surface = ocl.STLSurf()
    ocl.STLReader(str(stl), surface)
    batch = ocl.BatchDropCutter()
    batch.setSTL(surface)
    batch.setCutter(cutter)  # the batch keeps a raw pointer: ``cutter`` stays referenced here
    for x, y in xy:
        batch.appendPoint(ocl.CLPoint(float(x), float(y), -100.0))
    batch.run()
    got = batch.getCLPoints()
    assert np.allclose([[p.x, p.y] for p in got], xy)
    return np.array([p.z for p in got])


def finishing_points(path):
    """The points the finishing pass cuts at (not those at the safe height)."""
    pts = path.points
    return pts[pts[:, 2] < path.top_mm + path.safe_mm - 1e-9]


@pytest.mark.parametrize("kind", ["ball", "flat"])
def test_drop_cutter_agrees_with_opencamlib_at_every_finishing_point(tmp_path, kind):
    ocl = pytest.importorskip("opencamlib")
    z, s = relief()
    target = map_heights(z, 2.0, 5.0)
    tool = Tool(kind, 3.175)
    prog = program(target, s, tool, stepover_mm=0.8, direction="both")
    pts = finishing_points(prog.paths[-1])
    assert len(pts) > 500
    cutter = ocl.BallCutter(3.175, 20.0) if kind == "ball" else ocl.CylCutter(3.175, 20.0)
    ref = ocl_drop(stl_of(z, s, tmp_path / "r.stl"), cutter, pts[:, :2])
    np.testing.assert_allclose(pts[:, 2], ref, rtol=0, atol=0.01)
    surface = relief_surface(target, s)
    np.testing.assert_allclose(drop_cutter(surface, tool, pts[:, 0], pts[:, 1]), pts[:, 2],
                               rtol=0, atol=0)


def dense_reference(solid, tool, xy, n=24, per_edge=200):
    """The highest tip over dense samples of the mesh's upward triangles: every vertex, ``per_edge``
    points along each edge and a barycentric grid inside each triangle (a lower bound, close
    for fine samples)."""
    from scipy.spatial import cKDTree

    v, f = solid.vertices, solid.faces
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    up = np.cross(b - a, c - a)[:, 2] > 1e-12
    a, b, c = a[up], b[up], c[up]
    u, w = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    keep = u + w <= 1
    u, w = u[keep], w[keep]
    inside = (a[:, None] + u[None, :, None] * (b - a)[:, None]
              + w[None, :, None] * (c - a)[:, None]).reshape(-1, 3)
    t = np.linspace(0, 1, per_edge)[None, :, None]
    edges = np.concatenate([(p[:, None] + t * (q - p)[:, None]).reshape(-1, 3)
                            for p, q in ((a, b), (b, c), (c, a))])
    pts = np.concatenate([inside, edges])
    tree = cKDTree(pts[:, :2])
    out = []
    for x, y in xy:
        near = pts[tree.query_ball_point([x, y], tool.radius)]
        d = np.hypot(near[:, 0] - x, near[:, 1] - y)
        out.append((near[:, 2] - tool.profile(d)).max())
    return np.array(out)


@pytest.mark.parametrize("angle", [60.0, 90.0])
def test_v_bit_drop_cutter_agrees_with_dense_sampling_and_is_never_below_opencamlib(tmp_path,
                                                                                      angle):
    """OpenCAMLib's ConeCutter misses contacts of the cone with triangle edges (its heights
    there are those of the vertices alone), so the V-bit is checked against dense samples of
    the same triangles; OpenCAMLib never finds a higher tip."""
    ocl = pytest.importorskip("opencamlib")
    from nodes.mesh import relief_mesh

    z, s = relief(1)
    target = map_heights(z, 2.0, 5.0)
    tool = Tool("vbit", 3.175, angle)
    prog = program(target, s, tool, stepover_mm=1.5, direction="x")
    pts = finishing_points(prog.paths[-1])
    pick = pts[np.random.default_rng(0).choice(len(pts), 80, replace=False)]
    solid = relief_mesh(z, width_mm=z.shape[1] * s, depth_mm=5.0, base_mm=2.0)
    ref = dense_reference(solid, tool, pick[:, :2])
    assert np.all(pick[:, 2] >= ref - 1e-6)
    np.testing.assert_allclose(pick[:, 2], ref, rtol=0, atol=0.01)
    cone = ocl.ConeCutter(3.175, math.radians(angle / 2), 20.0)
    theirs = ocl_drop(stl_of(z, s, tmp_path / "v.stl"), cone, pts[:, :2])
    assert np.all(pts[:, 2] >= theirs - 1e-4)


def parse(text):
    """The program's lines through gcodeparser: one command a line, as (command, params)."""
    from gcodeparser import parse_gcode_lines

    lines = list(parse_gcode_lines(text))
    raw = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == len(raw)  # every line holds exactly one command
    assert [ln.line_index for ln in lines] == list(range(len(raw)))
    return [(ln.command_str, ln.params) for ln in lines]


def moves_of(commands, safe):
    """The G1 moves (start, end, feed) in machine coordinates; checks the rules on the way."""
    allowed = {"G21", "G90", "G17", "G0", "G1", "M3", "M5", "M30"}
    names = [c for c, _ in commands]
    assert set(names) <= allowed, set(names) - allowed
    assert names[:3] == ["G21", "G90", "G17"] and names[-2:] == ["M5", "M30"]
    first_motion = names.index("G1")
    assert "M3" in names[:first_motion]
    pos = {"X": None, "Y": None, "Z": None}
    feed, out = None, []
    for name, params in commands:
        assert set(params) <= {"X", "Y", "Z", "F", "S"}
        if name == "M3":
            assert params.get("S", 0) > 0
        if name not in ("G0", "G1"):
            assert not params.keys() & {"X", "Y", "Z"}
            continue
        new = dict(pos)
        new.update({k: float(v) for k, v in params.items() if k in "XYZ"})
        if name == "G0":
            assert "F" not in params
            assert new["Z"] is not None and new["Z"] >= safe - 1e-9
            assert pos["Z"] is None or pos["Z"] >= safe - 1e-9  # rapids only at the safe height
        else:
            feed = float(params.get("F", feed))
            moved_xy = new["X"] != pos["X"] or new["Y"] != pos["Y"]
            if moved_xy:
                assert new["Z"] <= 1e-9 and pos["Z"] <= 1e-9  # cutting moves stay below Z0
            out.append((dict(pos), new, feed, moved_xy))
        pos = new
    return out


def replay_by_sampling(moves, shape, spacing, tool, top, step=0.002):
    """The lower envelope of the tool over the pixel centres, sampling every G1 move every
    ``step`` mm or less (so that it rises ``step`` at most between samples; machine
    coordinates moved back up by ``top``)."""
    h, w = shape
    xc = (np.arange(w) + 0.5) * spacing
    yc = (h - np.arange(h) - 0.5) * spacing
    out = np.full(shape, top)
    for a, b, _, _ in moves:
        pa = np.array([a["X"], a["Y"], a["Z"] + top])
        pb = np.array([b["X"], b["Y"], b["Z"] + top])
        run = np.linalg.norm(pb[:2] - pa[:2])
        rise = abs(pb[2] - pa[2]) / run if run > 0 else 0.0
        n = max(int(np.ceil(run * max(1.0, rise) / step)), 1)  # a rise of step at most
        t = np.linspace(0, 1, n + 1)[:, None]
        p = pa + t * (pb - pa)
        c0 = max(int((p[:, 0].min() - tool.radius) / spacing) - 1, 0)
        c1 = min(int((p[:, 0].max() + tool.radius) / spacing) + 2, w)
        r0 = max(int((h * spacing - p[:, 1].max() - tool.radius) / spacing) - 1, 0)
        r1 = min(int((h * spacing - p[:, 1].min() + tool.radius) / spacing) + 2, h)
        gx, gy = np.meshgrid(xc[c0:c1], yc[r0:r1])
        d = np.hypot(gx[None] - p[:, 0, None, None], gy[None] - p[:, 1, None, None])
        val = np.where(d <= tool.radius, p[:, 2, None, None] + tool.profile(d), np.inf)
        out[r0:r1, c0:c1] = np.minimum(out[r0:r1, c0:c1], val.min(axis=0))
    return out


@pytest.mark.parametrize("tool,direction", [(Tool("ball", 3.175), "x"),
                                            (Tool("flat", 2.0), "y"),
                                            (Tool("vbit", 3.175, 90.0), "both")],
                         ids=["ball-x", "flat-y", "vbit-both"])
def test_the_g_code_follows_the_rules_and_replays_to_the_cut(tool, direction):
    pytest.importorskip("gcodeparser")
    z, s = relief(2, shape=(32, 44))
    target = map_heights(z, 2.0, 5.0)
    prog = program(target, s, tool, stepover_mm=0.6, direction=direction, rough_tool_mm=4.0,
                   stepdown_mm=1.5, allowance_mm=0.3, safe_mm=4.0, feed_mm_min=1200.0,
                   plunge_mm_min=250.0)
    assert [p.name for p in prog.paths] == ["roughing", "finishing"]
    top = float(target.max())
    replayed = np.full(target.shape, top)
    for path in prog.paths:
        text = gcode(path)
        assert "(" not in text and ")" not in text and ";" not in text
        moves = moves_of(parse(text), 4.0)
        for a, b, feed, moved_xy in moves:
            if not moved_xy and b["Z"] < a["Z"]:
                assert feed == 250.0  # plunges at the plunge feed
            elif moved_xy:
                assert feed == 1200.0
        replayed = np.minimum(replayed, replay_by_sampling(moves, target.shape, s, path.tool,
                                                           top))
    np.testing.assert_allclose(replayed, prog.cut, rtol=0, atol=0.005)
    # the moves never pass below the surface's vertices (beyond the last digit)
    closed = closing(target, s, tool).astype(np.float64)
    assert np.all(prog.cut >= target - CLEAR_MM)
    assert prog.summary["max_gouge_mm"] <= CLEAR_MM
    assert prog.summary["max_scallop_mm"] == pytest.approx(max((prog.cut - closed).max(), 0))


def test_roughing_keeps_the_allowance_and_steps_down():
    z, s = relief(3, shape=(32, 40))
    target = map_heights(z, 2.0, 5.0)
    prog = program(target, s, Tool("ball", 2.0), stepover_mm=1.0, rough_tool_mm=3.0,
                   stepdown_mm=1.2, allowance_mm=0.4)
    rough = prog.paths[0]
    assert rough.name == "roughing" and rough.levels >= 2
    top = float(target.max())
    alone = np.full(target.shape, top)
    a, b = rough.cutting()
    sweep_segments(target.shape, s, rough.tool, a, b, alone)
    assert np.all(alone >= np.minimum(target + 0.4, top) - CLEAR_MM)
    cutting = rough.points[np.nonzero(rough.moves == FEED)[0]]
    levels = np.unique(np.round(top - cutting[:, 2], 9))
    assert levels.max() <= 5.0 + 1e-9
    plunges = np.nonzero(rough.moves == PLUNGE)[0]
    depth = rough.points[plunges - 1, 2] - rough.points[plunges, 2]
    assert np.all(depth[1:] <= 1.2 + 1e-9)  # after the first, each level steps down at most
    assert rough.moves[0] == RAPID


def test_roughing_with_nothing_to_clear_is_an_empty_path():
    """Every point within the allowance of the stock's top: no level, no point and no move
    (a path's points and moves always go together)."""
    from nodes.carve.toolpath import roughing

    target = np.full((12, 16), 4.0)
    target[5, 6] = 3.8
    surface = relief_surface(target, 0.5)
    empty = roughing(surface, 3.0, stepdown_mm=1.0, allowance_mm=0.4, top_mm=4.0)
    assert empty.points.shape == (0, 3) and empty.moves.shape == (0,)
    assert (empty.passes, empty.levels, empty.name) == (0, 0, "roughing")
    assert empty.tool == Tool("flat", 3.0) and empty.top_mm == 4.0
    a, b = empty.cutting()
    assert a.shape == b.shape == (0, 3)
    full = roughing(surface, 3.0, stepdown_mm=1.0, allowance_mm=0.4, top_mm=6.5)
    assert full.levels == 3 and len(full.points) == len(full.moves) > 0  # 5.5, 4.5 and 4.4


def test_merge_keeps_every_skipped_sample_within_the_tolerance():
    rng = np.random.default_rng(4)
    x = np.linspace(0, 20, 800)
    z = np.cumsum(rng.normal(0, 0.0004, x.size)) + 0.02 * np.sin(x)
    pts = np.column_stack([x, np.zeros_like(x), z])
    kept = merge(pts, 0.002)
    assert len(kept) < len(pts) // 3 and np.all(kept[[0, -1]] == pts[[0, -1]])
    line = np.interp(x, kept[:, 0], kept[:, 2])
    assert np.abs(line - z).max() <= 0.002 + 1e-12


@pytest.mark.parametrize("at", [1, 2, 5, 8])
def test_merge_keeps_a_spike_wherever_it_is(at):
    """A sample standing off a straight line by more than the tolerance is kept, next to
    either end or inside, with its neighbours (a move from further away would pass them too
    far); no move passes more than the tolerance from a sample it skips."""
    x = np.linspace(0.0, 9.0, 10)
    z = 0.5 * x
    z[at] += 0.01
    kept = merge(np.column_stack([x, np.zeros_like(x), z]), 0.002)
    assert {0.0, x[at], 9.0} <= set(kept[:, 0]) and len(kept) <= 5
    assert set(kept[:, 0]) <= {0.0, x[at - 1], x[at], x[at + 1], 9.0}
    assert np.abs(np.interp(x, kept[:, 0], kept[:, 2]) - z).max() <= 0.002 + 1e-12
    both = merge(np.column_stack([x, np.zeros_like(x), 0.5 * x]), 0.002)
    np.testing.assert_array_equal(both[:, 0], [0.0, 9.0])


def test_summary_counts_lengths_and_time_at_the_feeds():
    z, s = relief(5, shape=(24, 32))
    target = map_heights(z, 2.0, 5.0)
    prog = program(target, s, Tool("ball", 2.0), stepover_mm=1.0, feed_mm_min=600.0,
                   plunge_mm_min=200.0, rapid_mm_min=3000.0)
    path = prog.paths[0]
    seg = np.linalg.norm(np.diff(path.points, axis=0), axis=1)
    mv = path.moves[1:]
    expect = (seg[mv == FEED].sum() / 600 + seg[mv == PLUNGE].sum() / 200
              + seg[mv == RAPID].sum() / 3000)
    got = prog.summary
    assert got["minutes"] == pytest.approx(expect)
    assert got["passes"] == path.passes == math.ceil(24 * s / 1.0) + 1
    assert got["path_mm"] == pytest.approx(seg[mv != RAPID].sum())


@pytest.mark.parametrize("direction", ["x", "y", "both"])
def test_a_finishing_path_enters_at_the_corner_stays_on_its_lines_and_leaves_at_the_safe_height(
        direction):
    """Each raster: a rapid at the safe height to the plate's lower-left corner, a plunge there
    to its drop-cutter height, then lines on the plate (on the raster's lines or along the
    plate's edges between them), and at the end straight up to the safe height."""
    from nodes.carve.toolpath import finishing

    t = rough_surface((16, 22), 12, amp=1.0).astype(np.float64)
    s, step = 0.25, 0.7
    surface = relief_surface(t, s)
    tool = Tool("ball", 1.5)
    top, safe = float(t.max()), 3.0
    path = finishing(surface, tool, direction=direction, stepover_mm=step, top_mm=top,
                     safe_mm=safe)
    pts, mv = path.points, path.moves
    assert len(pts) == len(mv) and mv[0] == RAPID
    W, H = 22 * s, 16 * s
    assert np.all((pts[:, 0] >= 0) & (pts[:, 0] <= W) & (pts[:, 1] >= 0) & (pts[:, 1] <= H))
    entries = np.nonzero(mv == RAPID)[0]
    assert len(entries) == (2 if direction == "both" else 1)
    corner = drop_cutter(surface, tool, [0.0], [0.0])[0]
    for k in entries:
        np.testing.assert_array_equal(pts[k], [0.0, 0.0, top + safe])
        assert mv[k + 1] == PLUNGE and np.array_equal(pts[k + 1], [0.0, 0.0, corner])
        if k:  # up from where the last raster ended, at the feed, before the rapid
            assert mv[k - 1] == FEED and pts[k - 1, 2] == top + safe
            assert np.array_equal(pts[k - 1, :2], pts[k - 2, :2])
    assert mv[-1] == FEED and pts[-1, 2] == top + safe
    assert np.array_equal(pts[-1, :2], pts[-2, :2])
    below = pts[:, 2] < top + safe
    xy = pts[below, :2]
    # every point on a raster line or on the plate's edge joining two lines
    n_lines = math.ceil(H / step - 1e-9) + 1 if direction != "y" else 0
    m_lines = math.ceil(W / step - 1e-9) + 1 if direction != "x" else 0
    on = np.zeros(len(xy), bool)
    if n_lines:
        on |= np.isclose(xy[:, 1:2], np.linspace(0, H, n_lines)[None], atol=1e-12).any(1)
        on |= np.isin(xy[:, 0], [0.0, W])
    if m_lines:
        on |= np.isclose(xy[:, 0:1], np.linspace(0, W, m_lines)[None], atol=1e-12).any(1)
        on |= np.isin(xy[:, 1], [0.0, H])
    assert on.all()
    assert path.passes == n_lines + m_lines
    # every point below the safe height is the drop-cutter there, at most the stock's top
    np.testing.assert_array_equal(pts[below, 2], np.minimum(
        drop_cutter(surface, tool, xy[:, 0], xy[:, 1]), top))
    # and the moves between them clear the surface's vertices
    excess, _ = clearance(surface, tool, pts[:-1], pts[1:])
    assert excess.max() <= CLEAR_MM


def test_bends_are_the_segments_beside_a_bend_and_the_ends():
    from nodes.carve.toolpath import bends

    z = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 3.0, 3.0, 3.0])
    # second differences at samples 1..8: 0 0 1 0 0 -1 0 0; the segments beside 3 and 6
    np.testing.assert_array_equal(bends(z, 0.5),
                                  [True, False, True, True, False, True, True, False, True])
    np.testing.assert_array_equal(bends(z, 1.0), [True] + [False] * 7 + [True])
    np.testing.assert_array_equal(bends(np.array([1.0, 2.0, 4.0]), 5.0), [True, True])
    np.testing.assert_array_equal(bends(np.array([1.0, 2.0]), 5.0), [True])
    assert bends(np.array([1.0]), 5.0).shape == (0,)


def test_a_move_that_cuts_into_a_vertex_is_split_at_its_lowest_place():
    from nodes.carve.toolpath import _clear

    t = np.full((9, 13), 2.0)
    t[4, 6] = 3.0  # a spike at (1.625, 1.125) mm
    surface = relief_surface(t, 0.25)
    tool = Tool("ball", 1.0)
    height = lambda xy: drop_cutter(surface, tool, xy[:, 0], xy[:, 1])  # noqa: E731
    line = np.array([[0.2, 1.125, 2.0], [3.0, 1.125, 2.0]])  # straight through the spike
    for pts in (line, np.vstack([[[0.1, 0.1, 5.0]], line])):  # the only move, the last
        out = _clear(surface, tool, pts, height, surface.z)
        assert len(out) > len(pts) and np.array_equal(out[0], pts[0])
        assert np.array_equal(out[-1], pts[-1])
        new = out[len(pts) - 2 + 1:-1]
        assert np.all(np.abs(new[:, 1] - 1.125) < 1e-12)  # on the move
        assert np.all((new[:, 0] > 0.2) & (new[:, 0] < 3.0))
        np.testing.assert_array_equal(new[:, 2], height(new[:, :2]))
        excess, _ = clearance(surface, tool, out[:-1], out[1:])
        assert excess.max() <= CLEAR_MM
    # a move that clears everything is kept as it is
    high = line + [0.0, 0.0, 1.5]
    np.testing.assert_array_equal(_clear(surface, tool, high, height, surface.z), high)


def test_the_program_of_an_empty_path_moves_nothing():
    from nodes.carve.toolpath import Toolpath

    empty = Toolpath(Tool("flat", 3.0), np.zeros((0, 3)), np.zeros(0, np.int8), 4.0, 5.0,
                     1000.0, 300.0, 12000.0, 0, 0, "roughing")
    assert gcode(empty) == "G21\nG90\nG17\nG0 Z5\nM3 S12000\nM5\nM30\n"


def test_a_flat_relief_is_cut_down_from_the_stock_top():
    """The stock is base_mm + depth_mm thick whatever the relief: on a flat one (all at the
    base) the finishing pass cuts the whole depth and leaves the plate flat."""
    target = np.full((20, 30), 2.0)
    prog = program(target, 0.5, Tool("flat", 3.0), stepover_mm=1.0, top_mm=7.0)
    path = prog.paths[0]
    assert path.top_mm == 7.0
    below = path.points[:, 2] < 7.0  # all but the rapids' and the last retract's points
    assert np.all(path.moves[below] != RAPID) and np.allclose(path.points[below, 2], 2.0)
    np.testing.assert_allclose(prog.cut, 2.0, atol=1e-12)
    assert "Z-5" in gcode(path)


def test_only_an_empty_mask_is_warned_about():
    from graph.context import Context

    h = np.outer(np.hanning(24), np.hanning(32)).astype(np.float32) * 10
    said = {}
    for name, mask in (("none", None), ("some", h > 2), ("empty", np.zeros(h.shape, bool))):
        ctx = Context(quiet=True)
        run_node("carve", {"height": h, "mask": mask}, ctx, width_mm=16.0, tool="ball",
                 tool_mm=2.0)
        said[name] = ctx.warnings
    assert said["none"] == [] and said["some"] == []
    assert len(said["empty"]) == 1 and "mask is empty" in said["empty"][0]
