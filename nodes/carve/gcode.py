"""A toolpath as G-code in the subset every hobby and shop controller reads.

Only what GRBL, LinuxCNC and Mach3 all read the same way: ``G21`` (millimetres), ``G90``
(absolute), ``G17`` (the XY plane), ``G0`` and ``G1`` with ``F`` (mm per minute), ``M3`` with
``S`` (spindle on, rpm), ``M5`` (spindle off) and ``M30`` (end). No arcs, no comments, one
move per line, each line one command; a coordinate is written only when it changes, and ``F``
only when the feed does (all three keep them modal).

The machine's zero: X0 Y0 at the stock's lower-left corner (the mesh node's origin) and Z0 at
its top, ``base_mm + depth_mm`` above the bed (the relief's highest point), so every Z that
cuts is at or below 0. Rapids (``G0``) run only at ``safe_mm`` above Z0 or higher: the program
rises there at the feed (``G1``) before a rapid; going down is at the plunge feed. A roughing
and a finishing path take two tools, so they are two programs; where there is nothing to cut,
:func:`idle` is the program that moves nothing.
"""

from __future__ import annotations

import numpy as np

from .toolpath import PLUNGE, RAPID, Toolpath


def number(v: float) -> str:
    """A coordinate to 0.1 micrometre, without trailing zeros (``-0`` written ``0``)."""
    text = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


IDLE = "G21\nG90\nG17\nM5\nM30\n"  # a program that moves nothing


def idle() -> str:
    """The program that sets the modes and ends, the spindle off: what a machine is given
    when there is nothing to cut (no roughing, say)."""
    return IDLE


def gcode(path: Toolpath) -> str:
    """The program of one toolpath (module docstring), lines ending in newlines.

    Parameters
    ----------
    path : Toolpath
        Points in the mesh node's frame (z above the bed); written as machine coordinates,
        Z = z - ``path.top_mm``.

    Returns
    -------
    str
    """
    safe = number(path.safe_mm)
    lines = ["G21", "G90", "G17", f"G0 Z{safe}",
             f"M3 S{number(path.spindle_rpm)}"]
    pts = np.asarray(path.points, np.float64)
    if len(pts):
        pts = pts - np.array([0.0, 0.0, path.top_mm])
    cur_text = [None, None, safe]  # where the machine is, as written
    feed = None
    for (x, y, z), move in zip(pts, path.moves):
        words = []
        texts = [number(x), number(y), number(z)]
        for k, axis in enumerate("XYZ"):
            if texts[k] != cur_text[k]:
                words.append(axis + texts[k])
        if not words:
            continue
        if move == RAPID:
            lines.append("G0 " + " ".join(words))
        else:
            rate = path.plunge_mm_min if move == PLUNGE else path.feed_mm_min
            if rate != feed:
                words.append("F" + number(rate))
                feed = rate
            lines.append("G1 " + " ".join(words))
        cur_text = texts
    if cur_text[2] != safe:
        lines.append(f"G1 Z{safe}" + ("" if feed == path.feed_mm_min
                                      else f" F{number(path.feed_mm_min)}"))
    lines += ["M5", "M30"]
    return "\n".join(lines) + "\n"
