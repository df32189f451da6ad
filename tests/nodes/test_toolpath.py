"""The toolpath node (nodes/carve/node.py): heights against OpenCAMLib on the mesh node's own
STL, the written G-code read back by a parser we did not write, replayed to the cut, the bad
inputs, the same bytes twice, the shipped recipe from the command line. Its value type and
files: tests/nodes/test_toolpath_io.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from graph.errors import InputDataError
from graph.types import Table
from nodes.carve.gcode import IDLE
from nodes.carve.morphology import closing
from nodes.carve.node import TOOLPATH_COLUMNS
from nodes.carve.reach import target_mm
from nodes.carve.toolpath import CLEAR_MM
from nodes.carve.tools import Tool
from tests.helpers import run_cli, write_recipe
from tests.nodes._run import run_node
from tests.nodes.test_carve import (moves_of, non_finite_error, ocl_drop, parse,
                                    replay_by_sampling)

PLACE = dict(width_mm=14.0, depth_mm=4.0, base_mm=2.0)


def relief(seed=0, shape=(40, 56)):
    """A rough relief (pixel units) with a narrow groove no 2 mm tool enters, and a mask that
    leaves a border of background."""
    rng = np.random.default_rng(seed)
    z = ndimage.gaussian_filter(rng.normal(size=shape), 2.5) * 40
    z[:, 20:23] -= 3.0
    mask = np.zeros(shape, bool)
    mask[4:-4, 5:-5] = True
    z[~mask] = np.nan  # the background may hold anything, as in the mesh node
    return z.astype(np.float32), mask


def finish(tool="ball", tool_mm=2.0, seed=0, **params):
    h, mask = relief(seed)
    out = run_node("toolpath", {"height": h, "mask": mask}, tool=tool, tool_mm=tool_mm,
                   **{**PLACE, **params})
    return h, mask, out


def program_points(text, safe):
    """The points the G1 moves reach below the safe height, in machine coordinates (X, Y, Z)."""
    moves = moves_of(parse(text), safe)
    return np.array([[b["X"], b["Y"], b["Z"]] for _, b, _, _ in moves
                     if b["Z"] < safe - 1e-9 and b["X"] is not None]), moves


# -- against OpenCAMLib ---------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["ball", "flat"])
def test_every_finishing_point_agrees_with_opencamlib_on_the_mesh_node_s_stl(tmp_path, kind):
    ocl = pytest.importorskip("opencamlib")
    from graph.registry import default_registry

    h, mask, out = finish(kind, 3.175, stepover_mm=0.7, direction="xy")
    solid = run_node("mesh", {"height": h, "mask": mask}, **PLACE)["mesh"]
    stl = tmp_path / "relief.stl"
    default_registry().writer_for("mesh", "stl").func(str(stl), solid, {})
    pts, _ = program_points(out["gcode"], 5.0)
    assert len(pts) > 300
    top = PLACE["base_mm"] + PLACE["depth_mm"]
    cutter = ocl.BallCutter(3.175, 20.0) if kind == "ball" else ocl.CylCutter(3.175, 20.0)
    ref = ocl_drop(stl, cutter, pts[:, :2])
    np.testing.assert_allclose(pts[:, 2] + top, ref, rtol=0, atol=0.01)


# -- the G-code, read by gcodeparser ----------------------------------------------------------

@pytest.mark.parametrize("tool,direction,rough", [("ball", "x", 0.0), ("flat", "y", 0.0),
                                                  ("vbit", "xy", 4.0)])
def test_the_program_follows_the_rules_and_replays_to_the_cut(tool, direction, rough):
    pytest.importorskip("gcodeparser")
    h, mask = relief(1, shape=(32, 44))
    out = run_node("toolpath", {"height": h, "mask": mask}, tool=tool, tool_mm=2.5,
                   angle_deg=90.0, stepover_mm=0.6, direction=direction, rough_tool_mm=rough,
                   stepdown_mm=1.5, safe_mm=3.0, feed_mm_min=1200.0, plunge_mm_min=250.0,
                   rpm=16000.0, **PLACE)
    top = PLACE["base_mm"] + PLACE["depth_mm"]
    target, _, spacing = target_mm(h, mask, **PLACE)
    replayed = np.full(target.shape, top)
    programs = [("rough", Tool("flat", rough))] if rough else []
    programs.append(("gcode", Tool(tool, 2.5, 90.0)))
    if not rough:
        assert out["rough"] == IDLE
    for port, bit in programs:
        text = out[port]
        assert "(" not in text and ";" not in text and text.endswith("M5\nM30\n")
        commands = parse(text)
        assert ("M3", {"S": 16000}) in commands
        moves = moves_of(commands, 3.0)  # G21 G90 G17 first; rapids only at the safe height
        assert moves[0][2] == 250.0  # the first move is a plunge, at the plunge feed
        for a, b, feed, moved_xy in moves:
            if moved_xy:
                assert feed == 1200.0 and b["Z"] <= 1e-9
            elif b["Z"] < a["Z"]:
                assert feed == 250.0
        replayed = np.minimum(replayed, replay_by_sampling(moves, target.shape, spacing, bit,
                                                           top))
    cut = out["cut"]
    assert cut.dtype == np.float32 and cut.shape == h.shape
    np.testing.assert_allclose(replayed, cut, rtol=0, atol=0.005)
    # never below the relief, beyond the G-code's last digit (and float32's rounding of cut)
    assert np.all(cut >= target - CLEAR_MM - 1e-6)


def test_the_table_and_the_preview():
    h, mask, out = finish("ball", 2.0, stepover_mm=0.5)
    table = out["table"]
    assert isinstance(table, Table)
    assert table.columns == ("path_mm", "rapid_mm", "minutes", "passes", "levels",
                             "max_scallop_mm", "max_left_mm")
    (path_mm, rapid_mm, minutes, passes, levels, scallop, left), = table.rows
    target, fg, spacing = target_mm(h, mask, **PLACE)
    plate_h = h.shape[0] * spacing
    assert passes == math.ceil(plate_h / 0.5 - 1e-9) + 1 and levels == 0
    assert path_mm >= passes * PLACE["width_mm"]
    assert minutes == pytest.approx(path_mm / 1000.0, rel=0.05)  # nearly all at the feed
    closed = closing(target, spacing, Tool("ball", 2.0)).astype(np.float64)
    assert scallop == pytest.approx(float((out["cut"] - closed)[fg].max()), abs=1e-6)
    assert left == pytest.approx(float((out["cut"] - target)[fg].max()), abs=1e-6)
    assert 0 < scallop <= left
    pic = out["preview"]
    assert pic.dtype == np.float32 and pic.shape == h.shape + (3,)
    assert 0 <= pic.min() and pic.max() <= 1
    orange = (pic[..., 0] > pic[..., 2] + 0.2).mean()
    assert orange > 0.3  # the finishing lines cover the picture


def test_the_stepover_defaults_to_a_tenth_of_the_tool():
    _, _, out = finish("ball", 3.0)
    _, _, spelled = finish("ball", 3.0, stepover_mm=0.3)
    assert out["gcode"] == spelled["gcode"]


def test_roughing_is_a_second_program_for_the_flat_mill():
    pytest.importorskip("gcodeparser")
    _, _, out = finish("ball", 2.0, stepover_mm=0.8, rough_tool_mm=4.0, stepdown_mm=1.0,
                       allowance_mm=0.4)
    (*_, passes, levels, _, _), = out["table"].rows
    assert levels >= 2
    rough, _ = program_points(out["rough"], 5.0)
    depths = np.unique(np.round(rough[:, 2], 4))
    assert depths.min() >= -PLACE["depth_mm"] - 1e-9 and len(depths) > levels
    # the finishing program is the same whether roughing runs first or not
    _, _, alone = finish("ball", 2.0, stepover_mm=0.8)
    assert out["gcode"] == alone["gcode"]
    assert alone["rough"] == IDLE and np.all(out["cut"] <= alone["cut"] + 1e-6)


def test_the_same_relief_gives_the_same_program():
    _, _, one = finish("ball", 2.0, stepover_mm=0.6, rough_tool_mm=3.0)
    _, _, two = finish("ball", 2.0, stepover_mm=0.6, rough_tool_mm=3.0)
    assert one["gcode"] == two["gcode"] and one["rough"] == two["rough"]
    assert one["gcode"].isascii() and np.array_equal(one["preview"], two["preview"])


# -- bad input --------------------------------------------------------------------------------

RECIPE = """
version: 1
nodes:
  s: {{type: sample, params: {{name: torus, size: 32}}}}
  t: {{type: toolpath, in: {{height: s.height, mask: s.mask}}, params: {{{p}}}}}
outputs:
  relief.nc: t.gcode
"""


@pytest.mark.parametrize("params,field", [
    ("width_mm: 20, tool_mm: 25", "tool_mm"),
    ("width_mm: 20, rough_tool_mm: 21", "rough_tool_mm"),
    ("stepover_mm: 0", "stepover_mm"),
    ("tool_mm: 2, stepover_mm: 2.5", "stepover_mm"),
    ("tool_mm: 20, stepover_mm: null", None),
    ("safe_mm: 0", "safe_mm"),
    ("safe_mm: -5", "safe_mm"),
    ("tool: vbit, angle_deg: 0", "angle_deg"),
    ("tool: vbit, angle_deg: 180", "angle_deg"),
    ("base_mm: 0", "base_mm"),
    ("base_mm: -3, depth_mm: 5", "base_mm"),
    ("stepdown_mm: 0, rough_tool_mm: 6", "stepdown_mm"),
])
def test_bad_params_are_one_line_errors_with_exit_code_2_before_any_work(tmp_path, capsys,
                                                                         params, field):
    recipe = write_recipe(tmp_path, RECIPE.format(p=params))
    if field is None:  # the default stepover (10% of the tool) is always within the tool
        code, _, err = run_cli(["validate", recipe], capsys)
        assert code == 0, err
        return
    for command in (["validate", recipe], ["run", recipe, "--out", tmp_path / "out",
                                           "--no-cache", "-q"]):
        code, _, err = run_cli(command, capsys)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
        assert "node 't'" in lines[0] and f"params.{field}" in lines[0], lines[0]
        assert "Traceback" not in err
    assert not (tmp_path / "out" / "relief.nc").exists()


@pytest.mark.parametrize("params,field", [
    ("width_mm: 40, tool_mm: 35", "tool_mm"),  # the plate is 30 mm tall
    ("width_mm: 40, rough_tool_mm: 35", "rough_tool_mm"),
    ("width_mm: 40, tool_mm: 0.1, stepover_mm: 0.001", "stepover_mm"),  # 30000 lines
    ("width_mm: 40, direction: y, tool_mm: 0.1, stepover_mm: 0.001", "stepover_mm"),
    ("width_mm: 40, tool_mm: 29, stepover_mm: 0.002", "stepover_mm"),  # a tool as wide as it
    ("width_mm: 40, rough_tool_mm: 0.001", "rough_tool_mm"),
    ("depth_mm: 50, rough_tool_mm: 6, stepdown_mm: 0.01", "stepdown_mm"),
    ("stepover_mm: 1e-300", "stepover_mm"),
    ("rough_tool_mm: 6, stepdown_mm: 1e-300", "stepdown_mm"),
])
def test_what_the_picture_decides_is_refused_when_run(tmp_path, capsys, params, field):
    """The scene sample at 32 px is 32 x 24: 40 mm wide, 30 mm tall."""
    recipe = write_recipe(tmp_path, RECIPE.format(p=params).replace("torus", "scene"))
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / "out", "--no-cache", "-q"],
                           capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
    assert "node 't'" in lines[0] and f"params.{field}" in lines[0], lines[0]


def test_non_finite_heights_are_a_one_line_error_naming_node_and_field(tmp_path):
    text = non_finite_error(tmp_path, "{type: toolpath, in: {height: h}, "
                            "params: {width_mm: 16}}", "relief.nc: c.gcode")
    assert "\n" not in text and "node 'c'" in text and "in.height" in text
    assert "non-finite" in text and "row 5, column 7" in text
    with pytest.raises(InputDataError):
        run_node("toolpath", {"height": np.full((8, 8), np.inf, np.float32)}, width_mm=8.0)
# -- the shipped recipe -----------------------------------------------------------------------

def test_the_carve_recipe_runs_from_the_command_line(tmp_path, capsys):
    pytest.importorskip("gcodeparser")
    import pathlib

    recipe = pathlib.Path(__file__).resolve().parents[2] / "graphs" / "carve.yaml"
    out = tmp_path / "out"
    argv = ["run", recipe, "--out", out, "--cache-dir", tmp_path / "cache", "-q",
            "--set", "scene.size=64"]
    code, _, err = run_cli(argv, capsys)
    assert code == 0, err
    for name in ("relief.nc", "rough.nc", "left.tif", "preview.png", "sheet.png", "reach.csv",
                 "toolpath.csv"):
        assert (out / name).is_file(), name
    assert (out / "rough.nc").read_text() == IDLE
    text = (out / "relief.nc").read_text()
    pts, _ = program_points(text, 5.0)  # checks the rules on the way
    assert pts[:, 2].max() <= 0 and pts[:, 2].min() >= -5.0  # inside the 7 mm stock, below Z0
    assert pts[:, 0].min() == 0 and pts[:, 0].max() == 80 and pts[:, 1].min() == 0
    first = (out / "relief.nc").read_bytes()
    code, _, err = run_cli(["run", recipe, "--out", tmp_path / "again", "--no-cache", "-q",
                            "--set", "scene.size=64"], capsys)
    assert code == 0, err
    assert (tmp_path / "again" / "relief.nc").read_bytes() == first


def test_the_work_estimate_grows_with_the_tool_until_it_covers_the_picture():
    from nodes.carve.node import work_seconds

    shape, spacing = (200, 300), 0.1  # 30 x 20 mm
    est = [sum(work_seconds(shape, spacing, Tool("ball", d), 0.5, "x")) for d in
           (1.0, 3.0, 10.0)]
    assert est[0] < est[1] < est[2]  # more pixels under a wider ball, each sample
    # a disc wider than the picture covers at most the picture: the same as one that covers
    # it just, on the same raster
    wide = [sum(work_seconds(shape, spacing, Tool("flat", d), 0.5, "x")) for d in
            (40.0, 80.0)]
    assert wide[0] == wide[1] > sum(work_seconds(shape, spacing, Tool("flat", 10.0), 0.5, "x"))
    # roughing adds a level of the flat mill's raster for each stepdown
    one = work_seconds(shape, spacing, Tool("ball", 3.0), 0.5, "x", 6.0, 1.0, 0.0, 1.0)[1]
    three = work_seconds(shape, spacing, Tool("ball", 3.0), 0.5, "x", 6.0, 1.0, 0.0, 3.0)[1]
    assert three == pytest.approx(2.0 * one)  # deep / stepdown + 1 levels: 4 against 2


@pytest.mark.parametrize("mill", [4.0, 0.8])
def test_roughing_a_relief_within_its_allowance_has_nothing_to_clear(mill):
    # a relief at the stock's top but for a dip of 0.2 mm (heights 1 map to the top, 0 to the
    # base 2 mm below): every point is within the 0.4 mm allowance of the top, so the flat
    # mill has no level to clear (an idle program, no pass, no level)
    flat = np.ones((24, 32), np.float32)
    flat[10, 12] = 0.9
    from graph.context import Context

    kw = dict(width_mm=16.0, depth_mm=2.0, base_mm=1.0, tool="ball", tool_mm=2.0,
              stepdown_mm=1.0, allowance_mm=0.4)
    ctx, ctx_alone = Context(quiet=True), Context(quiet=True)
    out = run_node("toolpath", {"height": flat}, ctx, rough_tool_mm=mill, **kw)
    alone = run_node("toolpath", {"height": flat}, ctx_alone, **kw)
    warned, quiet = ctx.warnings, ctx_alone.warnings
    assert out["rough"] == IDLE and out["gcode"] == alone["gcode"]
    assert out["table"].rows == alone["table"].rows  # no roughing pass nor level counted
    assert any("moves nothing" in w for w in warned) and not quiet


def test_only_an_empty_mask_is_warned_about():
    from graph.context import Context

    h = np.outer(np.hanning(16), np.hanning(20)).astype(np.float32) * 10
    said = {}
    for name, mask in (("none", None), ("some", h > 2), ("empty", np.zeros(h.shape, bool))):
        ctx = Context(quiet=True)
        run_node("toolpath", {"height": h, "mask": mask}, ctx, width_mm=10.0, tool="ball",
                 tool_mm=2.0, stepover_mm=1.0)
        said[name] = ctx.warnings
    assert said["none"] == [] and said["some"] == []
    assert len(said["empty"]) == 1 and "mask is empty" in said["empty"][0]


def test_the_minutes_take_the_rapids_at_the_default_rate():
    """docs/carving.md: rapids at rapid_mm_min, default 5000 mm/min."""
    h = np.outer(np.hanning(16), np.hanning(20)).astype(np.float32) * 10
    kw = dict(width_mm=10.0, tool="ball", tool_mm=2.0, stepover_mm=1.0, direction="xy")
    rows = {}
    for rate in (None, 5000.0, 2500.0):
        extra = {} if rate is None else {"rapid_mm_min": rate}
        rows[rate] = dict(zip(TOOLPATH_COLUMNS, run_node("toolpath", {"height": h},
                                                         **kw, **extra)["table"].rows[0]))
    assert rows[None] == rows[5000.0]
    rapid = rows[None]["rapid_mm"]
    assert rapid > 10.0  # across from the x raster's end to the y raster's start, and up
    assert rows[2500.0]["minutes"] - rows[None]["minutes"] == pytest.approx(
        rapid / 2500.0 - rapid / 5000.0, rel=1e-9)


def test_the_work_estimate_follows_the_samples_and_the_pixels_under_the_tool():
    """An upper estimate of the work: at least the raster's samples, each with the pixels under
    its tool (the disc's, at least the pixel under the tip, at most the picture), plus the
    finishing tool's closing, a pixel under the tool for each pixel of the picture."""
    from nodes.carve.node import (CLOSING_SECONDS, DISC_SECONDS, SAMPLE_SECONDS,
                                  work_seconds)
    from nodes.carve.toolpath import raster
    from nodes.carve.tools import disc

    shape, spacing = (60, 90), 0.1  # 9 x 6 mm
    h, w = shape

    def samples(direction, step):
        dirs = {"x": ["x"], "y": ["y"], "xy": ["x", "y"]}[direction]
        return sum(sum(len(line) for line in raster(w * spacing, h * spacing, d, step,
                                                    spacing)) for d in dirs)

    for tool in (Tool("ball", 0.002), Tool("flat", 2.0), Tool("vbit", 3.1, 60.0),
                 Tool("flat", 30.0)):
        under = min(int(np.isfinite(disc(tool, spacing)[1]).sum()), h * w)
        for direction in ("x", "y", "xy"):
            n = samples(direction, 0.5)
            least = (n * (SAMPLE_SECONDS + DISC_SECONDS[tool.kind] * under)
                     + h * w * under * CLOSING_SECONDS)
            fin, rough = work_seconds(shape, spacing, tool, 0.5, direction)
            assert rough == 0.0
            # pi r^2 + 1 pixels under a disc of r pixels: exact for a tool within a pixel
            low = 1.0 if under == 1 else 0.97
            assert least * low <= fin <= least * 1.12, (tool, direction)
    tiny = work_seconds(shape, spacing, Tool("ball", 0.002), 0.5, "x")[0]
    pixel = work_seconds(shape, spacing, Tool("ball", 0.02), 0.5, "x")[0]
    assert tiny == pytest.approx(pixel, rel=1e-3)  # narrower than a pixel: one pixel
    # the kinds' costs differ by the pixels under the tool alone: one pixel against the
    # whole picture for a tool wider than it
    by_kind = [work_seconds(shape, spacing, Tool(kind, d), 0.5, "x")[0]
               for d in (0.002, 30.0) for kind in ("ball", "flat")]
    one, whole = by_kind[0] - by_kind[1], by_kind[2] - by_kind[3]
    assert whole / one == pytest.approx(h * w, rel=1e-3)
    # roughing: the flat mill 2 allowances wider over its raster at 40% of it (along x, or
    # y for y), once a level
    long = (100, 200)  # 10 x 20 mm
    for direction in ("x", "y", "xy"):
        fin, rough = work_seconds(long, spacing, Tool("ball", 1.0), 0.5, direction, 4.0, 0.5,
                                  1.0, 1.5)
        n = sum(sum(len(line) for line in raster(20.0, 10.0, d, 1.6, spacing))
                for d in ("y" if direction == "y" else "x"))
        under = int(np.isfinite(disc(Tool("flat", 6.0), spacing)[1]).sum())
        least = 4 * n * (SAMPLE_SECONDS + DISC_SECONDS["flat"] * under)  # 1.5/0.5 + 1 levels
        assert least * 0.97 <= rough <= least * 1.1, direction
        assert fin == work_seconds(long, spacing, Tool("ball", 1.0), 0.5, direction)[0]
    # the defaults: no allowance, no depth (one level)
    assert (work_seconds(long, spacing, Tool("ball", 1.0), 0.5, "x", 4.0)
            == work_seconds(long, spacing, Tool("ball", 1.0), 0.5, "x", 4.0, 2.0, 0.0, 0.0))


def test_the_work_limit_is_30_seconds_a_512_square_and_grows_with_the_pixels():
    """docs/carving.md: more than 30 s per 512 x 512 pixels is refused."""
    from nodes.carve.node import work_limit

    assert work_limit(100 * 100) == work_limit(512 * 512) == 30.0
    assert work_limit(1024 * 1024) == pytest.approx(120.0)
    assert work_limit(512 * 768) == pytest.approx(45.0)


def test_the_work_check_refuses_what_the_estimate_puts_beyond_the_limit():
    """Just within the limit passes; just beyond it the message names the param to raise and
    the minutes the estimate gives (the relief's depth below the stock's top makes the
    levels)."""
    from nodes.carve.node import _check_work, work_limit, work_seconds

    target = np.full((64, 64), 3.0)
    target[10, 20] = 1.0  # 5 mm below the top at 6
    spacing, tool, step, mill = 0.25, Tool("ball", 2.0), 0.5, 3.0
    fin, one = work_seconds(target.shape, spacing, tool, step, "x", mill, 1.0, 0.3, 0.0)
    limit = work_limit(target.size)
    for share, refused in ((0.9, False), (1.1, True)):
        # levels = 5 / stepdown + 1 such that the estimate is that share of the limit
        stepdown = 5.0 / ((share * limit - fin) / one - 1.0)
        args = (target, spacing, 6.0, tool, step, "x", mill, stepdown, 0.3)
        total = sum(work_seconds(target.shape, spacing, tool, step, "x", mill, stepdown, 0.3,
                                 5.0))
        assert total == pytest.approx(share * limit)
        if not refused:
            _check_work(*args)
            continue
        with pytest.raises(InputDataError) as e:
            _check_work(*args)
        assert e.value.field == "stepdown_mm"
        assert f"about {total / 60:.3g} min" in str(e.value) and "raise stepdown_mm" in str(
            e.value) and "64 x 64 px" in str(e.value)
    # a roughing mill taller than the plate is refused before the estimate
    with pytest.raises(InputDataError) as e:
        _check_work(target[:2], spacing, 6.0, Tool("ball", 0.2), step, "x", 0.8, 1.0, 0.3)
    assert e.value.field == "rough_tool_mm"


@pytest.mark.parametrize("node,param", [("carve", "tool_mm"), ("toolpath", "tool_mm"),
                                        ("toolpath", "rough_tool_mm")])
def test_a_tool_wider_than_the_default_plate_is_refused_before_any_work(tmp_path, capsys,
                                                                        node, param):
    recipe = write_recipe(tmp_path, f"""
        version: 1
        nodes:
          s: {{type: sample, params: {{name: torus, size: 32}}}}
          c: {{type: {node}, in: {{height: s.height}}, params: {{{param}: 100.5}}}}
        outputs:
          t.csv: c.table
        """)
    code, _, err = run_cli(["validate", recipe], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "(width_mm 100)" in lines[0], err
    assert "node 'c'" in lines[0] and param in lines[0]


@pytest.mark.parametrize("node", ["carve", "toolpath"])
def test_the_nodes_report_their_two_steps_of_progress(node):
    from graph.context import Context

    h = np.outer(np.hanning(12), np.hanning(16)).astype(np.float32) * 10
    seen = []
    ctx = Context(node="c", quiet=True, on_progress=lambda *a: seen.append(a))
    params = dict(width_mm=8.0, tool_mm=1.0)
    if node == "toolpath":
        params["stepover_mm"] = 1.0
    run_node(node, {"height": h}, ctx, **params)
    assert seen == [("c", 1, 2), ("c", 2, 2)]


def test_the_reused_params_are_the_mesh_node_s_and_the_carve_node_s():
    from nodes.carve.node import carve_node, toolpath_node
    from nodes.mesh.node import mesh_node

    carve, path, mesh = carve_node.spec.param, toolpath_node.spec.param, mesh_node.spec.param
    assert carve("base_mm") == mesh("base_mm")
    assert carve("width_mm").doc == "X extent of the plate in mm (Y follows the aspect)"
    assert carve("width_mm").default == mesh("width_mm").default
    for name in ("width_mm", "tool", "angle_deg"):
        assert path(name) == carve(name)
    assert path("tool_mm").doc == "the finishing tool's diameter in mm"
    assert path("tool_mm").default == carve("tool_mm").default
    assert path("depth_mm").doc.startswith("relief depth in mm above the plate (the stock")


@pytest.mark.parametrize("node,params", [
    ("carve", "width_mm: 3.5"),  # the default 3.175 mm tool fits
    ("carve", "width_mm: 10, tool_mm: 10"),  # as wide as the plate
    ("toolpath", "width_mm: 3.5"),
    ("toolpath", "width_mm: 10, tool_mm: 10, rough_tool_mm: 10"),
    ("toolpath", "tool_mm: 2, stepover_mm: 2"),  # a stepover of the whole tool
])
def test_params_at_their_bounds_validate(tmp_path, capsys, node, params):
    recipe = write_recipe(tmp_path, f"""
        version: 1
        nodes:
          s: {{type: sample, params: {{name: torus, size: 32}}}}
          c: {{type: {node}, in: {{height: s.height}}, params: {{{params}}}}}
        outputs:
          t.csv: c.table
        """)
    code, _, err = run_cli(["validate", recipe], capsys)
    assert code == 0, err


def test_the_carve_node_searches_the_smallest_ball_once(monkeypatch):
    from nodes.carve import node, reach

    calls = []

    def counted(*args):
        calls.append(args[2:])
        return reach.ball_bracket(*args)[0]

    monkeypatch.setattr(reach, "smallest_ball", counted)
    monkeypatch.setattr(node, "smallest_ball", counted)
    h = np.outer(np.hanning(12), np.hanning(16)).astype(np.float32) * 10
    out = run_node("carve", {"height": h}, width_mm=8.0, tool_mm=1.0, tolerance_mm=0.05)
    assert calls == [(0.5, 0.05)] and out["table"].rows[0][3] > 0


def test_the_plan_time_checks_take_the_declared_defaults_of_missing_params():
    from graph.errors import ParamError
    from nodes.carve.node import carve_node, toolpath_node

    for spec in (carve_node.spec, toolpath_node.spec):
        spec.check({"width_mm": 3.5}, set())  # the default 3.175 mm tool fits
        with pytest.raises(ParamError) as e:
            spec.check({"tool_mm": 100.5}, set())  # wider than the default 100 mm plate
        assert e.value.field == "tool_mm" and "(width_mm 100)" in str(e.value)
