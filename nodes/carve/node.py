"""The carve and toolpath nodes: what a milling tool leaves on a relief, and the G-code that
cuts it (docs/carving.md).

Both place the relief as the mesh node does (``width_mm``, ``depth_mm``, ``base_mm``) and take
the same tool params (``tool``, ``tool_mm``, ``angle_deg``); the toolpath node reuses the carve
node's declarations of them, so that the two agree on what they mean.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from graph.errors import InputDataError, ParamError
from graph.node import Choice, Float, In, Out, declare
from graph.types import Table

from ..mesh.node import mesh_node
from ..mesh.solid import MAX_MM
from .gcode import gcode, idle
from .picture import path_picture
from .reach import carve, check_tool, smallest_ball, target_mm
from .toolpath import program
from .tools import KINDS, Tool

COLUMNS = ("max_left_mm", "mean_left_mm", "area_left_pct", "smallest_tool_mm")


def _mesh_param(name: str, doc: str | None = None):
    """The mesh node's declaration of ``name`` (same default and range), its doc replaced."""
    decl = mesh_node.spec.param(name)
    return decl if doc is None else dataclasses.replace(decl, doc=doc)


def _defaults(params, spec):
    """The params, each missing one at its declared default."""
    return {p.name: params.get(p.name, p.default) for p in spec.params}


def _check_carve(params, inputs):
    """Plan-time check: a tool no wider than the plate (its height is checked when run)."""
    p = _defaults(params, carve_node.spec)
    width, tool = p["width_mm"], p["tool_mm"]
    if tool > width:
        raise ParamError(f"a {tool:g} mm tool is wider than the plate (width_mm {width:g})",
                         field="tool_mm")


@declare("carve", version="1", check=_check_carve,
         inputs=[In("height", "height", doc="relief heights in pixel units"),
                 In("mask", "mask", optional=True,
                    doc="foreground; outside it the plate at the relief's ground level, as "
                        "the mesh node places it")],
         outputs=[Out("cut", "height", doc="the surface the tool cuts at zero stepover, in mm "
                      "above the bed"),
                  Out("left", "height", doc="material left above the relief (cut - target), "
                      "in mm"),
                  Out("table", "table", doc="one row: " + ", ".join(COLUMNS))],
         params=[_mesh_param("width_mm", "X extent of the plate in mm (Y follows the aspect)"),
                 _mesh_param("depth_mm", "relief depth in mm above the plate"),
                 _mesh_param("base_mm"),
                 Choice("tool", "ball", KINDS, "ball: ball-nose end mill; flat: flat end mill; "
                        "vbit: V-bit"),
                 Float("tool_mm", 3.175, "the tool's diameter in mm", gt=0, le=MAX_MM),
                 Float("angle_deg", 60.0, "vbit: the included angle of the V in degrees",
                       gt=0.0, lt=180.0),
                 Float("tolerance_mm", 0.05, "material left up to this height does not count "
                       "(area_left_pct, smallest_tool_mm)", ge=0, le=MAX_MM)])
def carve_node(height, mask, width_mm, depth_mm, base_mm, tool, tool_mm, angle_deg,
               tolerance_mm, ctx):
    """What a 3-axis milling tool leaves on the relief placed as the mesh node places it.

    ``cut`` is the greyscale closing of the relief in mm by the tool's shape (every tip
    position by drop-cutter, then what the tool sweeps; :mod:`nodes.carve.morphology`), never
    below the relief; ``left`` is ``cut`` minus the relief. Both are height maps in mm (not
    pixel units), so that the height writers and previews take them. The table's row: the
    largest and mean material left on the foreground, the share of the foreground (percent)
    where more than ``tolerance_mm`` is left, and the largest ball diameter that leaves
    nothing above ``tolerance_mm`` (:func:`nodes.carve.reach.smallest_ball`; searched up to
    the plate's shorter side and a ball 128 pixels across).
    """
    target, fg, spacing = target_mm(height, mask, width_mm, depth_mm, base_mm)
    target = target.astype(np.float32)  # what the closing takes: the float64 copy goes
    bit = Tool(tool, tool_mm, angle_deg)
    check_tool(bit, target.shape, spacing)
    if mask is not None and not fg.any():
        ctx.warn("the mask is empty: the figures are those of no foreground")
    with ctx.progress(2, "carve") as bar:
        got = carve(target, fg, spacing, bit, tolerance_mm, search=False)
        bar.update(1)
        smallest = smallest_ball(target, fg, spacing, tolerance_mm)
        bar.update(1)
    row = (got.max_left_mm, got.mean_left_mm, got.area_left_pct,
           smallest if math.isfinite(smallest) else None)
    return {"cut": got.cut, "left": got.left, "table": Table(COLUMNS, (row,))}


# -- toolpath ---------------------------------------------------------------------------------

TOOLPATH_COLUMNS = ("path_mm", "rapid_mm", "minutes", "passes", "levels", "max_scallop_mm",
                    "max_left_mm")
DIRECTIONS = {"x": "x", "y": "y", "xy": "both"}  # the param's values, as finishing() takes them
STEPOVER_SHARE = 0.1  # the default stepover, as a share of the tool's diameter
#: longest the node may be expected to take (:func:`work_seconds`) on a 512 x 512 picture
#: before it is refused; a larger picture may take longer in proportion to its pixels
WORK_SECONDS = 30.0
# the costs of the estimate: a raster sample, and a pixel under the tool at a sample by the
# tool's kind (drop-cutter, refinement, clearance and the replayed cut); a pixel of the picture
# for each pixel under the finishing tool (its closing, for the scallops). On two cores the
# estimate came out at 1.2 to 3.5 times the time taken (tools 3 to 99 mm, 141 to 1024 px;
# 17 times for a flat mill as wide as the picture, which merges its moves to a few).
SAMPLE_SECONDS = 40e-6
DISC_SECONDS = {"ball": 100e-9, "vbit": 50e-9, "flat": 20e-9}
CLOSING_SECONDS = 10e-9
RAPID_MM_MIN = 5000.0  # the rapids' rate of the time estimate


def _carve_param(name: str, doc: str | None = None):
    """The carve node's declaration of ``name``, its doc replaced."""
    decl = carve_node.spec.param(name)
    return decl if doc is None else dataclasses.replace(decl, doc=doc)


def stepover_of(stepover_mm, tool_mm: float) -> float:
    """The finishing stepover: ``stepover_mm``, or :data:`STEPOVER_SHARE` of the tool when
    None."""
    return STEPOVER_SHARE * float(tool_mm) if stepover_mm is None else float(stepover_mm)


def _check_toolpath(params, inputs):
    """Plan-time checks the params alone decide: the tools fit on the plate's width, the
    stepover is within the tool."""
    p = _defaults(params, toolpath_node.spec)
    width, tool = p["width_mm"], p["tool_mm"]
    if tool > width:
        raise ParamError(f"a {tool:g} mm tool is wider than the plate (width_mm {width:g})",
                         field="tool_mm")
    rough = p["rough_tool_mm"]
    if rough > width:
        raise ParamError(f"a {rough:g} mm roughing mill is wider than the plate (width_mm "
                         f"{width:g})", field="rough_tool_mm")
    step = stepover_of(p["stepover_mm"], tool)
    if step > tool:
        raise ParamError(f"stepover_mm {step:g} is more than the tool's diameter (tool_mm "
                         f"{tool:g}): the lines would leave ridges uncut", field="stepover_mm")


def _raster_samples(width_mm, height_mm, spacing, step, direction):
    """At most the samples of a raster (lines ``step`` apart, a sample a pixel) along x, y or
    both (a float: inf for a step too fine to count)."""
    count = 0.0
    for along, across in {"x": [(width_mm, height_mm)], "y": [(height_mm, width_mm)],
                          "xy": [(width_mm, height_mm), (height_mm, width_mm)]}[direction]:
        count += (across / step + 2.0) * (along / spacing + 2.0)
    return count


def work_seconds(shape, spacing, tool: Tool, step, direction, rough_tool_mm=0.0,
                 stepdown_mm=1.0, allowance_mm=0.0, deep_mm=0.0):
    """About how long the toolpath node takes (an upper estimate, the module's costs), as
    ``(finishing, roughing)`` seconds: every raster sample costs :data:`SAMPLE_SECONDS` plus
    :data:`DISC_SECONDS` of its tool's kind for each pixel under the tool, and the finishing
    tool's closing :data:`CLOSING_SECONDS` a pixel for each pixel under it; roughing runs its
    raster (a stepover of 40% of the mill) once a level, with a mill ``2 allowance_mm``
    wider, ``deep_mm`` down."""
    h, w = shape

    def disc(diameter):
        return min(math.pi * (0.5 * diameter / spacing) ** 2, float(h * w)) + 1.0

    def cost(kind, diameter, samples):
        return samples * (SAMPLE_SECONDS + DISC_SECONDS[kind] * disc(diameter))

    finishing = (cost(tool.kind, tool.diameter_mm,
                      _raster_samples(w * spacing, h * spacing, spacing, step, direction))
                 + h * w * disc(tool.diameter_mm) * CLOSING_SECONDS)
    roughing = 0.0
    if rough_tool_mm > 0:
        levels = deep_mm / stepdown_mm + 1.0
        lines = _raster_samples(w * spacing, h * spacing, spacing, 0.4 * rough_tool_mm,
                                "y" if direction == "y" else "x")
        roughing = cost("flat", rough_tool_mm + 2 * allowance_mm, levels * lines)
    return finishing, roughing


def work_limit(pixels: int) -> float:
    """The longest :func:`work_seconds` accepted for a picture of ``pixels``:
    :data:`WORK_SECONDS` up to 512 x 512, proportionally more above."""
    return WORK_SECONDS * max(1.0, pixels / 512 ** 2)


def _check_work(target, spacing, top, tool, step, direction, rough_tool_mm, stepdown_mm,
                allowance_mm):
    """The roughing mill fits on the plate, and the work is bounded (:func:`work_limit`)."""
    if rough_tool_mm > 0:
        check_tool(Tool("flat", rough_tool_mm), target.shape, spacing, field="rough_tool_mm")
    deep = top - float(target.min())
    finishing, roughing = work_seconds(target.shape, spacing, tool, step, direction,
                                       rough_tool_mm, stepdown_mm, allowance_mm, deep)
    limit = work_limit(target.size)
    if finishing + roughing > limit:
        h, w = target.shape
        one_level = roughing / (deep / stepdown_mm + 1.0)
        what, field = (("the finishing raster", "stepover_mm") if finishing >= roughing
                       else ("the roughing levels", "stepdown_mm") if one_level < limit / 2
                       else ("the roughing raster", "rough_tool_mm"))
        raise InputDataError(f"{what} would take about {(finishing + roughing) / 60:.3g} min "
                             f"to compute on {w} x {h} px, more than the {limit:g} s allowed: "
                             f"raise {field}", field=field)


@declare("toolpath", version="1", check=_check_toolpath,
         inputs=[In("height", "height", doc="relief heights in pixel units"),
                 In("mask", "mask", optional=True,
                    doc="foreground, where the table's figures are taken; outside it the "
                        "plate at the relief's ground level, cut as well")],
         outputs=[Out("gcode", "toolpath", doc="the finishing program (G-code: .nc, .gcode, "
                      ".ngc, .tap)"),
                  Out("rough", "toolpath", doc="the roughing program, run first with the "
                      "flat mill (rough_tool_mm 0: a program that moves nothing)"),
                  Out("cut", "height", doc="the surface the programs leave, scallops "
                      "included, in mm above the bed"),
                  Out("table", "table", doc="one row: " + ", ".join(TOOLPATH_COLUMNS)),
                  Out("preview", "image", doc="the moves drawn over the shaded relief")],
         params=[_carve_param("width_mm"),
                 _carve_param("depth_mm", "relief depth in mm above the plate (the stock is "
                              "base_mm + depth_mm thick)"),
                 _carve_param("base_mm", "material under the relief's lowest point in mm "
                              "(> 0: the relief lies inside the stock)"),
                 _carve_param("tool"),
                 _carve_param("tool_mm", "the finishing tool's diameter in mm"),
                 _carve_param("angle_deg"),
                 Float("stepover_mm", None, "distance between finishing lines in mm (default "
                       "10% of tool_mm; at most tool_mm)", gt=0, le=MAX_MM, nullable=True),
                 Choice("direction", "x", tuple(DIRECTIONS), "finishing lines along rows (x), "
                        "columns (y), or rows then columns (xy)"),
                 Float("feed_mm_min", 1000.0, "cutting feed in mm per minute", gt=0,
                       le=MAX_MM),
                 Float("plunge_mm_min", 300.0, "feed going down, in mm per minute", gt=0,
                       le=MAX_MM),
                 Float("rpm", 12000.0, "spindle speed in revolutions per minute", gt=0,
                       le=1e6),
                 Float("safe_mm", 5.0, "clearance above the stock's top for rapids, in mm",
                       gt=0, le=MAX_MM),
                 Float("rough_tool_mm", 0.0, "diameter of a flat end mill that roughs first, "
                       "in mm (0 = no roughing)", ge=0, le=MAX_MM),
                 Float("stepdown_mm", 1.0, "roughing: depth of each level in mm", gt=0,
                       le=MAX_MM),
                 Float("allowance_mm", 0.3, "roughing: material left for the finishing pass "
                       "in mm, up and sideways", ge=0, le=MAX_MM),
                 Float("rapid_mm_min", RAPID_MM_MIN, "the machine's rapid rate, for the time "
                       "estimate only (mm per minute)", gt=0, le=1e7)])
def toolpath_node(height, mask, width_mm, depth_mm, base_mm, tool, tool_mm, angle_deg,
                  stepover_mm, direction, feed_mm_min, plunge_mm_min, rpm, safe_mm,
                  rough_tool_mm, stepdown_mm, allowance_mm, rapid_mm_min, ctx):
    """G-code that carves the relief, placed as the mesh node places it, on a 3-axis machine.

    Finishing: raster lines ``stepover_mm`` apart along x, y or both, each point's height the
    exact drop-cutter on the relief's triangulated top (the tool never cuts into it), points
    within 0.002 mm of a straight move merged (:mod:`nodes.carve.toolpath`). With
    ``rough_tool_mm`` > 0 a flat end mill first clears levels ``stepdown_mm`` apart down to
    ``allowance_mm`` above the relief; that is the second program, ``rough`` (a program has one
    tool). Machine zero: X0 Y0 at the stock's lower-left corner, Z0 at its top (``base_mm +
    depth_mm`` above the bed); rapids only at ``safe_mm`` above Z0 (:mod:`nodes.carve.gcode`).
    ``cut`` is what both programs leave at the pixel centres; the table's row: cutting and
    rapid lengths, minutes at the feeds, raster lines, roughing levels, the largest scallop
    (what the stepover adds to what the tool leaves at zero stepover) and the largest
    material left above the relief, both on the foreground. Params that would take longer than
    :func:`work_limit` to compute (:func:`work_seconds`) are refused before the work.
    """
    target, fg, spacing = target_mm(height, mask, width_mm, depth_mm, base_mm)
    bit = Tool(tool, tool_mm, angle_deg)
    check_tool(bit, target.shape, spacing)
    step = stepover_of(stepover_mm, tool_mm)
    top = base_mm + depth_mm
    _check_work(target, spacing, top, bit, step, direction, rough_tool_mm, stepdown_mm,
                allowance_mm)
    if mask is not None and not fg.any():
        ctx.warn("the mask is empty: the figures are those of no foreground")
    with ctx.progress(2, "toolpath") as bar:
        prog = program(target, spacing, bit, stepover_mm=step, direction=DIRECTIONS[direction],
                       fg=fg, rough_tool_mm=rough_tool_mm, stepdown_mm=stepdown_mm,
                       allowance_mm=allowance_mm, safe_mm=safe_mm, feed_mm_min=feed_mm_min,
                       plunge_mm_min=plunge_mm_min, spindle_rpm=rpm, rapid_mm_min=rapid_mm_min,
                       top_mm=top)
        bar.update(1)
        rough = [p for p in prog.paths if p.name == "roughing"]
        if rough_tool_mm > 0 and not rough:
            ctx.warn("nothing stands more than allowance_mm above the relief: the roughing "
                     "program moves nothing")
        texts = {"gcode": gcode(prog.paths[-1]),
                 "rough": gcode(rough[0]) if rough else idle()}
        cut = prog.cut.astype(np.float32)
        prog.cut = None  # the float64 copy goes before the picture is made
        picture = path_picture(target, spacing, prog.paths)
        bar.update(1)
    s = prog.summary
    row = tuple(s[k] for k in TOOLPATH_COLUMNS)
    return {**texts, "cut": cut, "table": Table(TOOLPATH_COLUMNS, (row,)), "preview": picture}
