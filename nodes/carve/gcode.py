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

from ..jit import njit
from .toolpath import PLUNGE, RAPID, Toolpath


def number(v: float) -> str:
    """A coordinate to 0.1 micrometre, without trailing zeros (``-0`` written ``0``)."""
    text = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def tenths_um(values) -> np.ndarray:
    """Values in mm as int64 counts of 0.1 micrometre, rounded as :func:`number` rounds them
    (``number(v)`` is ``tenths_um(v)`` written with four decimals, trailing zeros dropped)."""
    v = np.asarray(values, np.float64)
    q = v * 1e4
    n = np.rint(q)
    # the product is within 1e-7 of the exact one (|v| <= 1e5 mm): nearly halfway between two
    # counts, Python's correctly rounded formatting decides
    near = np.flatnonzero(np.abs(np.abs(q - np.floor(q)) - 0.5) < 1e-6)
    out = np.atleast_1d(n.astype(np.int64))
    flat, vals = out.reshape(-1), np.atleast_1d(v).reshape(-1)
    for k in near:
        flat[k] = int(f"{vals[k]:.4f}".replace(".", ""))
    return out.reshape(v.shape)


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
    head = f"G21\nG90\nG17\nG0 Z{safe}\nM3 S{number(path.spindle_rpm)}\n"
    pts = np.asarray(path.points, np.float64)
    if len(pts):
        pts = pts - np.array([0.0, 0.0, path.top_mm])
    xyz = tenths_um(pts.reshape(-1, 3))
    buf = np.empty(LINE_BYTES * len(pts) + LINE_BYTES, np.uint8)
    feed, plunge = float(path.feed_mm_min), float(path.plunge_mm_min)
    safe_z = int(tenths_um(path.safe_mm))
    end, last_z, rate = _moves_text(
        np.ascontiguousarray(xyz[:, 0]), np.ascontiguousarray(xyz[:, 1]),
        np.ascontiguousarray(xyz[:, 2]), np.ascontiguousarray(path.moves, np.int8),
        safe_z, feed, plunge, _ascii("F" + number(feed)),
        _ascii("F" + number(plunge)), buf)
    body = buf[:end].tobytes().decode("ascii")
    del buf
    tail = ""
    if last_z != safe_z:
        tail = f"G1 Z{safe}" + ("" if rate == feed else f" F{number(feed)}") + "\n"
    return head + body + tail + "M5\nM30\n"


# the longest line a move writes: "G1 X-99999.9999 Y-99999.9999 Z-99999.9999 F" + a rate
LINE_BYTES = 96


def _ascii(text: str) -> np.ndarray:
    return np.frombuffer(text.encode("ascii"), np.uint8).copy()


@njit(cache=True)
def _put(buf, k, n):
    """Write the count ``n`` of 0.1 micrometre as :func:`number` writes it, at ``buf[k]``;
    returns the end."""
    if n < 0:
        buf[k] = 45  # -
        k += 1
        n = -n
    whole, frac = n // 10000, n % 10000
    start = k
    while True:
        buf[k] = 48 + whole % 10
        k += 1
        whole //= 10
        if whole == 0:
            break
    i, j = start, k - 1
    while i < j:
        buf[i], buf[j] = buf[j], buf[i]
        i += 1
        j -= 1
    if frac:
        digits = 4
        while frac % 10 == 0:
            frac //= 10
            digits -= 1
        buf[k] = 46  # .
        for d in range(digits, 0, -1):
            buf[k + d] = 48 + frac % 10
            frac //= 10
        k += digits + 1
    return k


@njit(cache=True)
def _moves_text(xs, ys, zs, moves, safe_z, feed, plunge, feed_text, plunge_text, buf):
    """The moves' lines into ``buf``: a move to each point (counts of 0.1 micrometre), only
    the coordinates that change, F only when the rate does. Returns (end, the last Z written,
    the last rate: NaN when none was)."""
    none = np.iinfo(np.int64).min
    cur = np.array([none, none, safe_z])
    rate = np.nan
    k = 0
    for i in range(xs.shape[0]):
        at = (xs[i], ys[i], zs[i])
        if at[0] == cur[0] and at[1] == cur[1] and at[2] == cur[2]:
            continue
        buf[k] = 71  # G
        buf[k + 1] = 48 if moves[i] == RAPID else 49
        k += 2
        for axis in range(3):
            if at[axis] != cur[axis]:
                buf[k] = 32
                buf[k + 1] = 88 + axis  # X, Y, Z
                k = _put(buf, k + 2, at[axis])
        if moves[i] != RAPID:
            r = plunge if moves[i] == PLUNGE else feed
            if r != rate:
                text = plunge_text if moves[i] == PLUNGE else feed_text
                buf[k] = 32
                k += 1
                for c in range(text.shape[0]):
                    buf[k + c] = text[c]
                k += text.shape[0]
                rate = r
        buf[k] = 10
        k += 1
        cur[0], cur[1], cur[2] = at[0], at[1], at[2]
    return k, cur[2], rate
