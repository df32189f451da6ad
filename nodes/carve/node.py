"""The carve node: what a milling tool leaves on a relief, in millimetres."""

from __future__ import annotations

import dataclasses
import math

from graph.errors import ParamError
from graph.node import Choice, Float, In, Out, declare
from graph.types import Table

from ..mesh.node import mesh_node
from ..mesh.solid import MAX_MM
from .reach import carve, check_tool, smallest_ball, target_mm
from .tools import KINDS, Tool

COLUMNS = ("max_left_mm", "mean_left_mm", "area_left_pct", "smallest_tool_mm")


def _mesh_param(name: str, doc: str | None = None):
    """The mesh node's declaration of ``name`` (same default and range), its doc replaced."""
    decl = mesh_node.spec.param(name)
    return decl if doc is None else dataclasses.replace(decl, doc=doc)


def _check_carve(params, inputs):
    """Plan-time check: a tool no wider than the plate (its height is checked when run)."""
    p = params.get
    width, tool = p("width_mm", 100.0), p("tool_mm", 3.175)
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
