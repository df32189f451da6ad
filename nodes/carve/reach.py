"""What a tool leaves on a relief: the carved surface, the material left, the ball that fits.

The relief's heights (pixel units) become millimetres as the mesh node maps them
(:func:`nodes.mesh.solid.map_heights`: ``min(0, min z)`` to ``base_mm``, ``max z`` to
``base_mm + depth_mm``), the background of a mask set to height 0 first, the relief's ground
level (the mesh node's ``crop: plate``); one pixel is ``width_mm / W`` mm. The tool's closing
(:mod:`nodes.carve.morphology`) is what it cuts at zero stepover; ``left = cut - target`` is
what stays above the relief. Its figures are taken over the foreground (the mask, or the whole
picture).

The smallest tool is searched over ball diameters: a larger ball leaves at least as much as a
smaller one (a ball and its shank are a union of translates of any smaller ball and shank), so
the balls that leave nothing above the tolerance are those up to one diameter. The search
doubles the diameter from two pixels until a ball leaves too much, then halves the bracket to
:data:`PRECISION` of the diameter; while halving only the points the last failing ball left
too much at are looked at again (a smaller ball leaves no more anywhere else). It stops at
:func:`largest_ball` (the plate's shorter side, and a radius of :data:`MAX_BALL_PX` pixels,
the largest disc worth its cost): a relief that such a ball finishes reports that diameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graph.errors import InputDataError

from ..mesh.solid import map_heights
from .morphology import closing, closing_at
from .tools import Tool

PRECISION = 0.005  # the smallest-ball search's bracket, as a share of the diameter
MAX_BALL_PX = 64  # the largest ball searched, as a radius in pixels


def target_mm(height: np.ndarray, mask: np.ndarray | None, width_mm: float, depth_mm: float,
              base_mm: float):
    """The relief in mm as the mesh node places it, its foreground and the pixel spacing.

    Parameters
    ----------
    height : (H, W) array
        Heights in pixel units; finite on the foreground (the background may hold anything).
    mask : (H, W) bool array or None
        Foreground; its outside is set to height 0 (the relief's ground level) first.
    width_mm, depth_mm, base_mm : float
        The mesh node's mapping.

    Returns
    -------
    target : (H, W) float64 array
        Heights in mm above the bed.
    fg : (H, W) bool array
        The foreground.
    spacing : float
        One pixel in mm.
    """
    z = np.array(height, np.float64)  # a copy of our own: masked and mapped in place
    fg = np.ones(z.shape, bool) if mask is None else np.asarray(mask, bool)
    if mask is not None:
        np.copyto(z, 0.0, where=~fg)
    if not np.isfinite(z).all():
        bad = ~np.isfinite(z)
        r, c = np.argwhere(bad)[0]
        raise InputDataError(f"height holds {int(bad.sum())} non-finite value(s) (first at "
                             f"row {r}, column {c})", field="height")
    target = map_heights(z, base_mm, depth_mm, out=z)
    if not np.isfinite(target).all():
        raise InputDataError("the heights' range is too large to place in mm", field="height")
    return target, fg, float(width_mm) / z.shape[1]


def check_tool(tool: Tool, shape, spacing: float, field: str = "tool_mm"):
    """A user error (naming ``field``) unless the tool fits on the plate (``shape`` pixels of
    ``spacing`` mm)."""
    h, w = shape
    for side, n in (("width", w), ("height", h)):
        if tool.diameter_mm > n * spacing:
            raise InputDataError(f"a {tool.diameter_mm:g} mm tool is wider than the plate's "
                                 f"{side} ({n * spacing:g} mm)", field=field)


@dataclass(frozen=True)
class Carved:
    """What a tool leaves: ``cut`` and ``left`` (H x W float32, mm) and their figures."""

    cut: np.ndarray
    left: np.ndarray
    max_left_mm: float
    mean_left_mm: float
    area_left_pct: float
    smallest_tool_mm: float


def carve(target: np.ndarray, fg: np.ndarray, spacing: float, tool: Tool,
          tolerance_mm: float, search: bool = True) -> Carved:
    """The surface ``tool`` cuts on ``target`` at zero stepover, and what it leaves.

    Parameters
    ----------
    target : (H, W) array
        Heights in mm (finite).
    fg : (H, W) bool array
        Where the figures are taken.
    spacing : float
        One pixel in mm.
    tool : Tool
    tolerance_mm : float
        Material left up to this height does not count (``area_left_pct``, the ball search).
    search : bool
        Search the smallest tool (:func:`smallest_ball`); NaN otherwise.

    Returns
    -------
    Carved
        ``cut`` (the closing, at least ``target``), ``left = cut - target`` (>= 0), the
        largest and mean ``left`` over the foreground, the share of the foreground (percent)
        where ``left > tolerance_mm`` and the largest ball diameter leaving nothing above it.
    """
    t32 = np.ascontiguousarray(target, np.float32)
    cut = closing(t32, spacing, tool)
    left = cut - t32  # exact: the cut lies within a factor two of the target, or at it
    sel = left[fg]
    n = max(sel.size, 1)
    smallest = smallest_ball(t32, fg, spacing, tolerance_mm) if search else math.nan
    return Carved(cut=cut, left=left,
                  max_left_mm=float(sel.max()) if sel.size else 0.0,
                  mean_left_mm=float(sel.astype(np.float64).sum() / n),
                  area_left_pct=100.0 * float(np.count_nonzero(sel > tolerance_mm)) / n,
                  smallest_tool_mm=smallest)


def largest_ball(shape, spacing: float) -> float:
    """The largest ball diameter :func:`smallest_ball` tries (mm)."""
    h, w = shape
    return min(h * spacing, w * spacing, 2 * MAX_BALL_PX * spacing)


def smallest_ball(target: np.ndarray, fg: np.ndarray, spacing: float, tolerance_mm: float):
    """The largest ball diameter (mm) that leaves nothing above ``tolerance_mm`` on the
    foreground (module docstring: the search, its precision and its cap).

    Parameters
    ----------
    target : (H, W) array
        Heights in mm (finite).
    fg : (H, W) bool array
    spacing : float
        One pixel in mm.
    tolerance_mm : float

    Returns
    -------
    float
        A diameter that leaves at most ``tolerance_mm`` everywhere on the foreground; one
        :data:`PRECISION` larger leaves more, unless it is :func:`largest_ball`.
    """
    lo, _ = ball_bracket(target, fg, spacing, tolerance_mm)
    return lo


def ball_bracket(target: np.ndarray, fg: np.ndarray, spacing: float, tolerance_mm: float):
    """``(lo, hi)``: ball ``lo`` leaves at most ``tolerance_mm`` on the foreground, ball ``hi``
    more (``hi`` is None when :func:`largest_ball` passes); ``hi - lo <= PRECISION * hi``."""
    t = np.ascontiguousarray(target, np.float32)
    fg = np.asarray(fg, bool)
    if not fg.any():
        return largest_ball(t.shape, spacing), None
    top = largest_ball(t.shape, spacing)

    def too_much(diameter, where):
        """The points of ``where`` the ball leaves more than the tolerance at."""
        ball = Tool("ball", diameter)
        if where is fg:
            left = closing(t, spacing, ball) - t
        else:
            left = closing_at(t, where, spacing, ball) - t
        return where & (left > tolerance_mm)

    lo, hi, bad = 0.0, None, None
    d = min(2.0 * spacing, top)
    while True:
        found = too_much(d, fg)
        if found.any():
            hi, bad = d, found
            break
        lo = d
        if d >= top:
            return lo, None
        d = min(2.0 * d, top)
    while hi - lo > PRECISION * hi:
        d = 0.5 * (lo + hi)
        found = too_much(d, bad)
        if found.any():
            hi, bad = d, found
        else:
            lo = d
    return lo, hi
