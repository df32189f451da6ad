"""Raster toolpaths over a relief: finishing lines by drop-cutter, optional roughing levels.

Coordinates are the mesh node's (:mod:`nodes.mesh`): x right from the plate's left edge, y up
from its lower edge, z up from the bed, in mm; the stock's top (the relief's highest point,
``base_mm + depth_mm``) is the machine's Z0 (:mod:`nodes.carve.gcode`).

Finishing: lines along x (or y, or x then y) ``stepover_mm`` apart, the first and last on the
plate's edges, sampled every ``sample_mm`` (a pixel by default). Each sample's height is the
exact drop-cutter on the relief's triangulated top (:mod:`nodes.carve.dropcutter`), so the tool
never cuts into it there; next to a sample where the line bends (:func:`bends`), a segment's
midpoint more than ``merge_mm`` off the line between its ends is added (down to 1/64 of a
sample), so that the moves follow steps and ridges. Samples within ``merge_mm`` of the straight move that skips them are then
merged (a corridor of slopes from each kept point: the move passes within ``merge_mm``
vertically of every skipped sample). Last, a move that passes more than :data:`CLEAR_MM` below
a vertex of the surface (a pixel centre, where the tool is lowest over it,
:func:`nodes.carve.dropcutter.clearance`) is split there at that point's own drop-cutter
height, until none does. Lines run back and forth, joined along the plate's edge by moves
made the same way; x and y lines are joined over the top at the safe height.

Roughing (optional) uses a flat end mill: the same raster at ``rough_stepover_mm`` on levels
``stepdown_mm`` apart from the top, at each point the lower of the level and the surface plus
``allowance_mm`` (the drop-cutter of a mill ``2 allowance_mm`` wider, raised by
``allowance_mm``, so that the allowance holds sideways too), never above the stock's top.
Each level runs the raster the other way round from the last, so that a level starts where the
last ended, straight below it. It stops at the first level at or below the surface plus
allowance everywhere.

:func:`replay` is the surface the moves leave at the pixel centres, scallops included: the
lower envelope of the tool along every cutting move (:func:`nodes.carve.dropcutter.sweep_segments`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..jit import njit
from .dropcutter import (Surface, clearance, drop_cutter, relief_surface, sweep_segments,
                         vertex_blocks)
from .tools import Tool

RAPID, FEED, PLUNGE = 0, 1, 2  # how a move reaches its point: G0, G1 at the feed, G1 plunging
DIRECTIONS = ("x", "y", "both")
REFINE_LEVELS = 6  # a segment is halved at most this many times (1/64 of a sample)
CLEAR_MM = 1e-4  # a move may pass this far below a vertex of the surface (the G-code's digits)
CLEAR_ROUNDS = 12  # rounds of splitting the moves that pass lower
BAND = 512  # rows at a time where the figures avoid whole-picture temporaries


@dataclass
class Toolpath:
    """One tool's moves: ``points`` (N x 3, mm, the mesh node's frame) and ``moves`` (N, how each
    point is reached: :data:`RAPID`, :data:`FEED` or :data:`PLUNGE`; the first from the
    machine's position, at the safe height), with what the program needs to cut them."""

    tool: Tool
    points: np.ndarray
    moves: np.ndarray
    top_mm: float  # the stock's top above the bed: the machine's Z0
    safe_mm: float  # the rapids' height above Z0
    feed_mm_min: float
    plunge_mm_min: float
    spindle_rpm: float
    passes: int  # raster lines cut
    levels: int = 1  # roughing levels (1 for a finishing pass)
    name: str = "finishing"

    def cutting(self):
        """The G1 moves as ``(start, end)`` point arrays (M x 3 each)."""
        k = np.nonzero(self.moves[1:] != RAPID)[0] + 1
        return self.points[k - 1], self.points[k]


@dataclass
class Program:
    """Toolpaths over one relief (roughing first, if any), the surface they leave and their
    figures."""

    paths: list
    cut: np.ndarray  # H x W float64, mm: what the moves leave at the pixel centres
    summary: dict = field(default_factory=dict)


def raster(width_mm: float, height_mm: float, direction: str, stepover_mm: float,
           sample_mm: float):
    """The raster's lines, each an (n, 2) array of (x, y) samples, back and forth.

    Lines run along ``direction`` (x or y) ``stepover_mm`` apart or less, the first and the
    last on the plate's edges; samples lie ``sample_mm`` apart or less, both ends on the edges.
    Every other line is reversed, so that a line ends where the next begins, across."""
    if direction not in ("x", "y"):
        raise ValueError(f"direction must be x or y, got {direction!r}")
    along, across = (width_mm, height_mm) if direction == "x" else (height_mm, width_mm)
    n_along = max(int(math.ceil(along / sample_mm - 1e-9)), 1)
    n_across = max(int(math.ceil(across / stepover_mm - 1e-9)), 1)
    s = np.linspace(0.0, along, n_along + 1)
    lines = []
    for k, c in enumerate(np.linspace(0.0, across, n_across + 1)):
        t = s if k % 2 == 0 else s[::-1]
        xy = np.stack([t, np.full_like(t, c)], 1) if direction == "x" else \
            np.stack([np.full_like(t, c), t], 1)
        lines.append(xy)
    return lines


def _heights(surface: Surface, tool: Tool, lift: float = 0.0, floor=None, ceiling=None):
    """The tip heights a raster uses at points (k x 2): the drop-cutter raised by ``lift``,
    clipped to ``floor`` and ``ceiling`` (a roughing level, the stock's top)."""

    def height(xy):
        z = drop_cutter(surface, tool, xy[:, 0], xy[:, 1]) + lift
        if floor is not None:
            z = np.maximum(z, floor)
        if ceiling is not None:
            z = np.minimum(z, ceiling)
        return z

    return height


def _drop_lines(height, lines, merge_mm: float):
    """Each line's samples with their tip heights (n x 3, ``height`` of the points), refined
    where a segment's midpoint is more than ``merge_mm`` off the line between its ends."""
    out = []
    counts = [len(xy) for xy in lines]
    allxy = np.concatenate(lines)
    allz = height(allxy)
    start = 0
    for n in counts:
        out.append(np.column_stack([allxy[start:start + n], allz[start:start + n]]))
        start += n
    check = [bends(pts[:, 2], merge_mm / 4) for pts in out]  # the segments to look at
    for _ in range(REFINE_LEVELS):
        mids, owners = [], []
        for k, pts in enumerate(out):
            idx = np.nonzero(check[k])[0]
            if idx.size:
                mids.append(0.5 * (pts[idx, :2] + pts[idx + 1, :2]))
                owners.append((k, idx))
        if not mids:
            break
        mz = height(np.concatenate(mids))
        pos = 0
        for (k, idx), mxy in zip(owners, mids):
            zm = mz[pos:pos + len(idx)]
            pos += len(idx)
            pts = out[k]
            off = np.abs(zm - 0.5 * (pts[idx, 2] + pts[idx + 1, 2])) > merge_mm
            sel = idx[off]
            fresh = np.zeros(len(pts) - 1 + len(sel), bool)
            if len(sel):
                out[k] = np.insert(pts, sel + 1, np.column_stack([mxy[off], zm[off]]), axis=0)
                seg = np.arange(len(pts) - 1)
                moved = seg + np.searchsorted(sel, seg, side="left")  # each old segment's place
                fresh[moved[sel]] = True  # both halves of a halved segment are looked at again
                fresh[moved[sel] + 1] = True
            check[k] = fresh
    return out


def bends(z: np.ndarray, tol_mm: float) -> np.ndarray:
    """The segments between evenly spaced samples ``z`` that are worth halving: those next to
    a sample where the line bends by more than ``tol_mm`` (its second difference), and the
    first and the last. Where the drop-cutter heights are smooth, a midpoint lies within about
    an eighth of the second difference of the chord."""
    n = len(z) - 1
    if n < 2:
        return np.ones(max(n, 0), bool)
    dd = np.full(n + 1, np.inf)
    dd[1:-1] = np.abs(z[:-2] - 2.0 * z[1:-1] + z[2:])
    return np.maximum(dd[:-1], dd[1:]) > tol_mm


def merge(points: np.ndarray, tol_mm: float) -> np.ndarray:
    """The points of a straight line's samples (n x 3, in order) that moves must keep so that
    each move passes within ``tol_mm`` vertically of every sample it skips (both ends kept)."""
    pts = np.ascontiguousarray(points, np.float64)
    if len(pts) <= 2:
        return pts.copy()
    t = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1])))])
    keep = np.zeros(len(pts), np.bool_)
    _corridor(t, np.ascontiguousarray(pts[:, 2]), float(tol_mm), keep)
    return pts[keep]


@njit(cache=True)
def _corridor(t, z, tol, keep):
    """Greedy merging: from each kept point the farthest sample that a straight move can reach
    passing within ``tol`` of all samples between (the slopes allowed by each sample narrow a
    corridor; the move ends at the last sample whose own slope was still inside it)."""
    n = t.shape[0]
    keep[0] = True
    i = 0
    while i < n - 1:
        lo, hi = -np.inf, np.inf
        last = i + 1
        j = i + 1
        while j < n:
            dt = t[j] - t[i]
            if dt <= 0.0:  # a repeated sample: it goes where its twin goes
                last = j
                j += 1
                continue
            s = (z[j] - z[i]) / dt
            if lo <= s <= hi:
                last = j
            lo = max(lo, (z[j] - tol - z[i]) / dt)
            hi = min(hi, (z[j] + tol - z[i]) / dt)
            if lo > hi:
                break
            j += 1
        keep[last] = True
        i = last


def _link(a, b, sample_mm):
    """The samples of the move along the plate's edge from point a to point b (x, y)."""
    d = math.hypot(b[0] - a[0], b[1] - a[1])
    n = max(int(math.ceil(d / sample_mm - 1e-9)), 1)
    u = np.linspace(0.0, 1.0, n + 1)[:, None]
    return (1 - u) * np.asarray(a[:2])[None] + u * np.asarray(b[:2])[None]


def _zigzag(surface, tool, lines, sample_mm, merge_mm, lift=0.0, floor=None, ceiling=None):
    """One raster's points (lines joined by edge moves) and the number of lines."""
    height = _heights(surface, tool, lift, floor, ceiling)
    runs = [lines[0]]
    for prev, nxt in zip(lines, lines[1:]):
        runs += [_link(prev[-1], nxt[0], sample_mm), nxt]
    dropped = _drop_lines(height, runs, merge_mm)
    pts = np.concatenate([merge(p, merge_mm)[(1 if k else 0):] for k, p in enumerate(dropped)])
    keep = surface.z if not lift and ceiling is None else \
        np.minimum(surface.z + lift, np.inf if ceiling is None else ceiling)
    return _clear(surface, tool, pts, height, keep), len(lines)


def _clear(surface, tool, pts, height, keep):
    """The points with moves split where they pass more than :data:`CLEAR_MM` below a vertex
    of heights ``keep`` (a new point at the lowest place, at its own ``height``)."""
    look = np.arange(len(pts) - 1)  # the moves to look at: all, then the new halves
    blocks = vertex_blocks(keep)
    for _ in range(CLEAR_ROUNDS):
        excess, where = clearance(surface, tool, pts[look], pts[look + 1], keep,
                                  threshold=CLEAR_MM, blocks=blocks)
        hit = excess > CLEAR_MM
        if not hit.any():
            break
        bad = look[hit]
        t = np.clip(where[hit], 0.01, 0.99)[:, None]
        xy = pts[bad, :2] + t * (pts[bad + 1, :2] - pts[bad, :2])
        pts = np.insert(pts, bad + 1, np.column_stack([xy, height(xy)]), axis=0)
        first = bad + np.arange(len(bad))  # where each split move's first half now starts
        look = np.concatenate([first, first + 1])
        look.sort()
    return pts


def finishing(surface: Surface, tool: Tool, *, direction: str = "x", stepover_mm: float,
              sample_mm: float | None = None, merge_mm: float = 0.002, top_mm: float,
              safe_mm: float = 5.0, feed_mm_min: float = 1000.0, plunge_mm_min: float = 300.0,
              spindle_rpm: float = 12000.0) -> Toolpath:
    """The finishing raster of ``tool`` over ``surface`` (module docstring).

    Parameters
    ----------
    surface : Surface
        The relief's top, :func:`nodes.carve.dropcutter.relief_surface`.
    tool : Tool
    direction : {"x", "y", "both"}
    stepover_mm : float
        Distance between lines (at most).
    sample_mm : float, optional
        Distance between samples along a line (at most); the pixel spacing by default.
    merge_mm : float
        Samples within this height of a straight move are merged into it.
    top_mm : float
        The stock's top (mm above the bed), the machine's Z0.
    safe_mm, feed_mm_min, plunge_mm_min, spindle_rpm : float
        Rapid height above Z0, cutting and plunging feeds, spindle speed.

    Returns
    -------
    Toolpath
    """
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")
    sample = float(sample_mm or surface.spacing)
    dirs = ("x", "y") if direction == "both" else (direction,)
    points, moves, passes = [], [], 0
    for d in dirs:
        lines = raster(surface.width_mm, surface.height_mm, d, stepover_mm, sample)
        pts, n = _zigzag(surface, tool, lines, sample, merge_mm, ceiling=top_mm)
        _enter(points, moves, pts, top_mm + safe_mm)
        passes += n
    _leave(points, moves, top_mm + safe_mm)
    return Toolpath(tool, np.concatenate(points), np.concatenate(moves), float(top_mm),
                    float(safe_mm), float(feed_mm_min), float(plunge_mm_min), float(spindle_rpm),
                    passes)


def roughing(surface: Surface, diameter_mm: float, *, stepdown_mm: float, allowance_mm: float,
             stepover_mm: float | None = None, direction: str = "x",
             sample_mm: float | None = None, merge_mm: float = 0.002, top_mm: float,
             safe_mm: float = 5.0, feed_mm_min: float = 1000.0, plunge_mm_min: float = 300.0,
             spindle_rpm: float = 12000.0) -> Toolpath:
    """Roughing levels with a flat end mill of ``diameter_mm`` (module docstring).

    Parameters
    ----------
    surface : Surface
    diameter_mm : float
        The flat end mill's diameter.
    stepdown_mm : float
        Distance between levels (> 0).
    allowance_mm : float
        Material left for the finishing pass, up and sideways (>= 0).
    stepover_mm : float, optional
        Distance between lines; 40% of the diameter by default.
    direction : {"x", "y"}
    sample_mm, merge_mm, top_mm, safe_mm, feed_mm_min, plunge_mm_min, spindle_rpm
        As :func:`finishing`'s.

    Returns
    -------
    Toolpath
        ``levels`` levels of ``passes / levels`` lines each.
    """
    if not stepdown_mm > 0:
        raise ValueError(f"stepdown_mm must be > 0, got {stepdown_mm!r}")
    if direction not in ("x", "y"):
        raise ValueError(f"roughing runs along x or y, got {direction!r}")
    mill = Tool("flat", diameter_mm)
    reach = Tool("flat", diameter_mm + 2.0 * allowance_mm)  # the allowance sideways
    sample = float(sample_mm or surface.spacing)
    step = float(stepover_mm or 0.4 * diameter_mm)
    lines = raster(surface.width_mm, surface.height_mm, direction, step, sample)
    xy = np.concatenate(lines)
    lowest = float(np.min(drop_cutter(surface, reach, xy[:, 0], xy[:, 1]))) + allowance_mm
    points, moves, passes, levels = [], [], 0, 0
    level = top_mm
    while level > lowest:
        level = max(level - stepdown_mm, lowest)
        pts, n = _zigzag(surface, reach, lines, sample, merge_mm, lift=allowance_mm,
                         floor=level, ceiling=top_mm)
        if points and np.allclose(points[-1][-1][:2], pts[0][:2]):
            points.append(pts[:1])
            moves.append(np.array([PLUNGE], np.int8))
            points.append(pts[1:])
            moves.append(np.full(len(pts) - 1, FEED, np.int8))
        else:
            _enter(points, moves, pts, top_mm + safe_mm)
        passes += n
        levels += 1
        lines = [xy[::-1] for xy in lines[::-1]]  # the next level starts where this one ends
    if not points:  # nothing above the surface plus the allowance: no roughing
        return Toolpath(mill, np.zeros((0, 3)), np.zeros(0, np.int8), float(top_mm),
                        float(safe_mm), float(feed_mm_min), float(plunge_mm_min),
                        float(spindle_rpm), 0, 0, "roughing")
    _leave(points, moves, top_mm + safe_mm)
    return Toolpath(mill, np.concatenate(points), np.concatenate(moves), float(top_mm),
                    float(safe_mm), float(feed_mm_min), float(plunge_mm_min),
                    float(spindle_rpm), passes, levels, "roughing")


def _enter(points, moves, pts, safe_z):
    """Append a raster: up to the safe height if below it, across at it, down at the plunge
    feed, then the raster's points at the feed."""
    x, y, z = pts[0]
    if points:
        last = points[-1][-1]
        if last[2] < safe_z:
            points.append(np.array([[last[0], last[1], safe_z]]))
            moves.append(np.array([FEED], np.int8))
    points.append(np.array([[x, y, safe_z], [x, y, z]]))
    moves.append(np.array([RAPID, PLUNGE], np.int8))
    points.append(pts[1:])
    moves.append(np.full(len(pts) - 1, FEED, np.int8))


def _leave(points, moves, safe_z):
    last = points[-1][-1]
    points.append(np.array([[last[0], last[1], safe_z]]))
    moves.append(np.array([FEED], np.int8))


def replay(paths, shape, spacing: float, top_mm: float) -> np.ndarray:
    """The surface the paths' cutting moves leave at the pixel centres of an ``shape`` grid
    (``spacing`` mm a pixel), the stock's top where no move reaches: each path's tool swept
    along its G1 moves (:func:`nodes.carve.dropcutter.sweep_segments`)."""
    out = np.full(tuple(shape), float(top_mm))
    for path in paths:
        a, b = path.cutting()
        sweep_segments(shape, spacing, path.tool, a, b, out)
    return out


def summary(paths, cut: np.ndarray, target: np.ndarray, closed: np.ndarray, fg: np.ndarray,
            rapid_mm_min: float) -> dict:
    """The figures of a program: lengths, estimated minutes, passes and what is left.

    ``path_mm`` (G1 moves), ``rapid_mm`` (G0 moves), ``minutes`` (each move at its feed,
    rapids at ``rapid_mm_min``), ``passes`` (raster lines), ``levels`` (roughing levels),
    ``max_left_mm`` (``cut - target`` on ``fg``), ``max_scallop_mm`` (``cut - closed``,
    what the stepover adds to what the finishing tool leaves at zero stepover, on ``fg``) and
    ``max_gouge_mm`` (``target - cut`` anywhere, at most :data:`CLEAR_MM`).
    """
    path_mm = rapid_mm = minutes = 0.0
    passes = levels = 0
    for p in paths:
        if len(p.points) < 2:
            continue
        seg = np.linalg.norm(np.diff(p.points, axis=0), axis=1)
        mv = p.moves[1:]
        feed = seg[mv == FEED].sum()
        plunge = seg[mv == PLUNGE].sum()
        rapid = seg[mv == RAPID].sum()
        path_mm += feed + plunge
        rapid_mm += rapid
        minutes += feed / p.feed_mm_min + plunge / p.plunge_mm_min + rapid / rapid_mm_min
        passes += p.passes
        levels += p.levels if p.name == "roughing" else 0
    fgs = np.asarray(fg, bool)
    left = scallop = gouge = 0.0
    for r0 in range(0, cut.shape[0], BAND):  # by bands of rows: no full-size temporaries
        rows = slice(r0, r0 + BAND)
        c, t, f = cut[rows], target[rows], fgs[rows]
        if f.any():
            left = max(left, float((c - t)[f].max()))
            scallop = max(scallop, float((c - np.asarray(closed[rows], np.float64))[f].max()))
        gouge = max(gouge, float((t - c).max()))
    return {"path_mm": float(path_mm), "rapid_mm": float(rapid_mm), "minutes": float(minutes),
            "passes": int(passes), "levels": int(levels), "max_left_mm": left,
            "max_scallop_mm": scallop, "max_gouge_mm": gouge}


def program(target: np.ndarray, spacing: float, tool: Tool, *, stepover_mm: float,
            direction: str = "x", fg: np.ndarray | None = None, sample_mm: float | None = None,
            merge_mm: float = 0.002, rough_tool_mm: float = 0.0, stepdown_mm: float = 1.0,
            allowance_mm: float = 0.3, rough_stepover_mm: float | None = None,
            safe_mm: float = 5.0, feed_mm_min: float = 1000.0, plunge_mm_min: float = 300.0,
            spindle_rpm: float = 12000.0, rapid_mm_min: float = 5000.0,
            top_mm: float | None = None) -> Program:
    """Roughing (``rough_tool_mm > 0``) and finishing toolpaths over a relief in mm.

    Parameters
    ----------
    target : (H, W) array
        Heights in mm above the bed at the pixel centres (e.g.
        :func:`nodes.carve.reach.target_mm`).
    spacing : float
        One pixel in mm.
    tool : Tool
        The finishing tool.
    stepover_mm, direction, sample_mm, merge_mm
        The finishing raster (:func:`finishing`).
    fg : (H, W) bool array, optional
        Where the summary's figures are taken (everywhere by default).
    rough_tool_mm, stepdown_mm, allowance_mm, rough_stepover_mm
        Roughing with a flat end mill of that diameter (0 = none; :func:`roughing`).
    safe_mm, feed_mm_min, plunge_mm_min, spindle_rpm, rapid_mm_min
        Rapid height above Z0, feeds and spindle speed; the rapid rate for the estimate.
    top_mm : float, optional
        The stock's top above the bed, the machine's Z0 (``base_mm + depth_mm``); the
        highest target height by default. Never below it.

    Returns
    -------
    Program
        The paths (roughing first), the surface they leave (:func:`replay`) and the
        :func:`summary`.
    """
    from .morphology import closing

    t = np.asarray(target, np.float64)
    surface = relief_surface(t, spacing)
    top = float(t.max()) if top_mm is None else max(float(top_mm), float(t.max()))
    common = dict(sample_mm=sample_mm, merge_mm=merge_mm, top_mm=top, safe_mm=safe_mm,
                  feed_mm_min=feed_mm_min, plunge_mm_min=plunge_mm_min,
                  spindle_rpm=spindle_rpm)
    paths = []
    if rough_tool_mm > 0:
        rough = roughing(surface, rough_tool_mm, stepdown_mm=stepdown_mm,
                         allowance_mm=allowance_mm, stepover_mm=rough_stepover_mm,
                         direction="y" if direction == "y" else "x", **common)
        if len(rough.points):
            paths.append(rough)
    paths.append(finishing(surface, tool, direction=direction, stepover_mm=stepover_mm,
                           **common))
    cut = replay(paths, t.shape, spacing, top)
    closed = closing(t, spacing, tool)
    fg = np.ones(t.shape, bool) if fg is None else fg
    return Program(paths, cut, summary(paths, cut, t, closed, fg, rapid_mm_min))
