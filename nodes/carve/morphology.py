"""What a tool can reach on a sampled surface: greyscale morphology by the tool's shape.

Dropped at ``p`` onto a surface ``T`` (mm at the pixel centres), an upright tool's tip stops
at ``D(p) = max over |q - p| <= R of T(q) - f(|q - p|)`` (drop-cutter), a greyscale dilation
by the negated profile ``-f`` on the tool's disc (:mod:`nodes.carve.tools`). Moved over every
point, the tools' surfaces leave their lower envelope ``C(q) = min over |p - q| <= R of D(p) +
f(|q - p|)``, an erosion: ``C`` is the greyscale closing of ``T`` by the tool, at least ``T``,
equal to it where the tool fits, and a closing twice is the closing once. The tool's centre
stays over the picture (as the toolpath's does, :mod:`nodes.carve.toolpath`): beyond it there
is neither surface nor tool. So ``D`` is ``scipy.ndimage.grey_dilation`` with
``mode="constant", cval=-inf`` and ``C`` is ``grey_erosion`` of ``D`` with ``cval=+inf``, both
with :func:`nodes.carve.tools.structure`; away from the border, ``grey_closing`` itself.

The kernels take the disc row by row (a maximum over a disc is the maximum over its rows of
maxima along them), four offsets of a row a trip, each output row in segments of columns, and
skip what cannot change a segment: a row of the disc whose best value (the largest sample under
the segment's window less the row's smallest profile) does not beat the segment's worst, and,
in the erosion, the points already down on the target (the result is clipped to it there).
Offsets whose profile exceeds the surface's range never win and are left out. Rows are taken
from the disc's middle outwards, where the tool is lowest, so that early rows settle most.

The kernels work in float32 (twice the lanes of float64; a relief of a few mm is exact to about
1e-6 mm): on a float32 surface the results are scipy's to within float32 rounding (scipy adds
in float64 and rounds each pass to float32; here the profile is rounded to float32 once).
"""

from __future__ import annotations

import numpy as np

from ..jit import njit, prange
from .tools import Tool, disc

SEGMENT = 64  # columns of an output row tested together for skipping


def _rows(tool: Tool, spacing: float, span: float):
    """The disc's rows in the kernels' order (middle outwards), their half-widths trimmed to the
    offsets whose profile is at most ``span`` (the others never win), and the profile."""
    half, prof, p = disc(tool, spacing)
    limit = span * (1.0 + 1e-5) + 1e-6  # with room for float32 rounding
    half = half.copy()
    for i in range(2 * p + 1):
        row = prof[i, p:p + half[i] + 1]
        ok = np.nonzero(row <= limit)[0]
        half[i] = ok[-1] if ok.size else -1
    order = [0]
    for k in range(1, p + 1):
        order += [-k, k]
    order = np.array([d for d in order if half[d + p] >= 0], np.int64)
    return order, half, np.ascontiguousarray(prof, np.float32), p


def _surface(a, what="surface") -> np.ndarray:
    a = np.ascontiguousarray(a, np.float32)
    if a.ndim != 2 or min(a.shape) < 1:
        raise ValueError(f"{what} must be a non-empty H x W array, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{what} holds non-finite values")
    return a


def tip_heights(surface: np.ndarray, spacing: float, tool: Tool) -> np.ndarray:
    """Drop-cutter at every pixel centre: the height of the tool's tip resting on the samples.

    Parameters
    ----------
    surface : (H, W) array
        Heights in mm at the pixel centres (finite).
    spacing : float
        Pixel spacing in mm.
    tool : Tool

    Returns
    -------
    (H, W) float32 array
        ``D(p)``, the dilation of the surface by the tool's negated profile (module docstring);
        at least the surface everywhere.
    """
    t = _surface(surface)
    order, half, prof, p = _rows(tool, spacing, float(np.ptp(t)))
    out = np.empty_like(t)
    _dilate(t, order, half, prof, p, SEGMENT, _everywhere(t.shape), out)
    return out


def swept(tips: np.ndarray, spacing: float, tool: Tool, floor: np.ndarray | None = None):
    """The lower envelope of the tool with its tip at ``tips`` over every pixel centre.

    Parameters
    ----------
    tips : (H, W) array
        Tip heights in mm (finite), e.g. :func:`tip_heights`.
    spacing : float
        Pixel spacing in mm.
    tool : Tool
    floor : (H, W) array, optional
        A surface the result is clipped to from below (the target: the tool never cuts into
        it); the points already down on it are not worked on further.

    Returns
    -------
    (H, W) float32 array
        ``C(q)``, the erosion of ``tips`` by the tool's profile, at least ``floor``.
    """
    d = _surface(tips, "tips")
    fl = np.full_like(d, -np.inf) if floor is None else _surface(floor, "floor")
    if fl.shape != d.shape:
        raise ValueError(f"floor is {fl.shape}, tips {d.shape}")
    order, half, prof, p = _rows(tool, spacing, float(np.ptp(d)))
    out = np.empty_like(d)
    _erode(d, fl, order, half, prof, p, SEGMENT, out)
    return out


def closing(surface: np.ndarray, spacing: float, tool: Tool) -> np.ndarray:
    """The surface a tool leaves when it visits every pixel centre (zero stepover).

    Parameters
    ----------
    surface : (H, W) array
        The target heights in mm at the pixel centres (finite).
    spacing : float
        Pixel spacing in mm.
    tool : Tool

    Returns
    -------
    (H, W) float32 array
        The greyscale closing of ``surface`` by the tool (module docstring): at least
        ``surface`` everywhere, equal to it where the tool fits.
    """
    t = _surface(surface)
    order, half, prof, p = _rows(tool, spacing, float(np.ptp(t)))
    tips = np.empty_like(t)
    _dilate(t, order, half, prof, p, SEGMENT, _everywhere(t.shape), tips)
    # the tips lie within the surface's range, so the same trimmed disc serves the erosion
    out = np.empty_like(t)
    _erode(tips, t, order, half, prof, p, SEGMENT, out)
    return out


def closing_at(surface: np.ndarray, where: np.ndarray, spacing: float, tool: Tool):
    """:func:`closing` at the points of ``where`` only (+inf elsewhere).

    The tips are dropped only where a point of ``where`` can use them (within the tool's
    radius), so a few points cost little whatever the picture's size.
    """
    t = _surface(surface)
    where = np.asarray(where, bool)
    order, half, prof, p = _rows(tool, spacing, float(np.ptp(t)))
    tips = np.empty_like(t)
    _dilate(t, order, half, prof, p, SEGMENT, _reach(where, p, SEGMENT), tips)
    out = np.empty_like(t)
    _erode(tips, np.where(where, t, np.float32(np.inf)), order, half, prof, p, SEGMENT, out)
    return out


def _everywhere(shape):
    return np.ones((shape[0], -(-shape[1] // SEGMENT)), np.bool_)


def _reach(where: np.ndarray, p: int, seg: int) -> np.ndarray:
    """Per row and segment of ``seg`` columns: whether a point of ``where`` lies within ``p``
    rows and ``p`` columns of it."""
    h, w = where.shape
    nseg = -(-w // seg)
    run = np.zeros((h, w + 1), np.int32)  # counts within a row: w < 2^31
    np.cumsum(where, axis=1, dtype=np.int32, out=run[:, 1:])
    x0 = np.arange(nseg) * seg
    lo = np.clip(x0 - p, 0, w)
    hi = np.clip(x0 + seg + p, 0, w)
    near = (run[:, hi] - run[:, lo]) > 0  # h x nseg: a point within p columns, same row
    down = np.zeros((h + 1, nseg), np.int64)
    np.cumsum(near, axis=0, out=down[1:])
    r = np.arange(h)
    return (down[np.clip(r + p + 1, 0, h)] - down[np.clip(r - p, 0, h)]) > 0


@njit(cache=True, boundscheck=False)
def _raise(src, dst, g):
    """dst[i] = max(dst[i], src[i] - g), as a select (so that the loop is vectorised)."""
    for i in range(dst.shape[0]):
        v = src[i] - g
        o = dst[i]
        dst[i] = v if v > o else o


@njit(cache=True, boundscheck=False)
def _raise4(src, dst, g0, g1, g2, g3):
    """dst[i] = max(dst[i], src[i + k] - g_k for k = 0..3): four offsets a trip, one store."""
    for i in range(dst.shape[0]):
        o = dst[i]
        v = src[i] - g0
        o = v if v > o else o
        v = src[i + 1] - g1
        o = v if v > o else o
        v = src[i + 2] - g2
        o = v if v > o else o
        v = src[i + 3] - g3
        o = v if v > o else o
        dst[i] = o


@njit(cache=True, boundscheck=False)
def _lower4(src, dst, g0, g1, g2, g3):
    """dst[i] = min(dst[i], src[i + k] + g_k for k = 0..3)."""
    for i in range(dst.shape[0]):
        o = dst[i]
        v = src[i] + g0
        o = v if v < o else o
        v = src[i + 1] + g1
        o = v if v < o else o
        v = src[i + 2] + g2
        o = v if v < o else o
        v = src[i + 3] + g3
        o = v if v < o else o
        dst[i] = o


@njit(cache=True, boundscheck=False)
def _lower(src, dst, g):
    """dst[i] = min(dst[i], src[i] + g), as a select."""
    for i in range(dst.shape[0]):
        v = src[i] + g
        o = dst[i]
        dst[i] = v if v < o else o


@njit(cache=True, parallel=True, boundscheck=False)
def _dilate(src, order, half, prof, p, seg, active, dst):
    """dst[y, x] = max over the disc's offsets (dy, dx) with (y + dy, x + dx) on the picture of
    src[y + dy, x + dx] - prof[dy + p, dx + p]; ``order`` lists the rows dy to take, ``half``
    their half-widths (index dy + p). Only the segments ``seg`` columns wide with
    ``active[y, b]`` are worked on (the others keep src)."""
    h, w = src.shape
    nseg = (w + seg - 1) // seg
    for y in prange(h):
        out = dst[y]
        for x in range(w):
            out[x] = src[y, x]
        worst = np.empty(nseg)
        for b in range(nseg):
            m = out[b * seg]
            for x in range(b * seg + 1, min(b * seg + seg, w)):
                m = min(m, out[x])
            worst[b] = m
        for k in range(order.shape[0]):
            dy = order[k]
            yy = y + dy
            if yy < 0 or yy >= h:
                continue
            hw = half[dy + p]
            pr = prof[dy + p]
            gmin = pr[p]
            row = src[yy]
            for b in range(nseg):
                if not active[y, b]:
                    continue
                x0 = b * seg
                x1 = min(x0 + seg, w)
                lo = max(x0 - hw, 0)
                hi = min(x1 + hw, w)
                m = row[lo]
                for i in range(lo + 1, hi):
                    m = max(m, row[i])
                if m - gmin <= worst[b]:
                    continue
                dx = -hw
                while dx <= hw:
                    if dx + 3 <= hw and x0 + dx >= 0 and x1 + dx + 3 <= w:
                        _raise4(row[x0 + dx:x1 + dx + 3], out[x0:x1], pr[dx + p],
                                pr[dx + p + 1], pr[dx + p + 2], pr[dx + p + 3])
                        dx += 4
                    else:
                        a = max(x0, -dx)
                        e = min(x1, w - dx)
                        if a < e:  # (e < 0 when the offset is wider than the picture)
                            _raise(row[a + dx:e + dx], out[a:e], pr[dx + p])
                        dx += 1
                m = out[x0]
                for x in range(x0 + 1, x1):
                    m = min(m, out[x])
                worst[b] = m


@njit(cache=True, parallel=True, boundscheck=False)
def _erode(src, floor, order, half, prof, p, seg, dst):
    """dst[y, x] = max(floor[y, x], min over the disc's offsets (dy, dx) with (y + dy, x + dx)
    on the picture of src[y + dy, x + dx] + prof[dy + p, dx + p]); arguments as
    :func:`_dilate`'s. A segment's points already at or below ``floor`` are done."""
    h, w = src.shape
    nseg = (w + seg - 1) // seg
    for y in prange(h):
        out = dst[y]
        fl = floor[y]
        for x in range(w):
            out[x] = src[y, x]
        worst = np.empty(nseg)
        for b in range(nseg):
            m = -np.inf
            for x in range(b * seg, min(b * seg + seg, w)):
                if out[x] > fl[x]:
                    m = max(m, out[x])
            worst[b] = m
        for k in range(order.shape[0]):
            dy = order[k]
            yy = y + dy
            if yy < 0 or yy >= h:
                continue
            hw = half[dy + p]
            pr = prof[dy + p]
            gmin = pr[p]
            row = src[yy]
            for b in range(nseg):
                if worst[b] == -np.inf:
                    continue
                x0 = b * seg
                x1 = min(x0 + seg, w)
                lo = max(x0 - hw, 0)
                hi = min(x1 + hw, w)
                m = row[lo]
                for i in range(lo + 1, hi):
                    m = min(m, row[i])
                if m + gmin >= worst[b]:
                    continue
                dx = -hw
                while dx <= hw:
                    if dx + 3 <= hw and x0 + dx >= 0 and x1 + dx + 3 <= w:
                        _lower4(row[x0 + dx:x1 + dx + 3], out[x0:x1], pr[dx + p],
                                pr[dx + p + 1], pr[dx + p + 2], pr[dx + p + 3])
                        dx += 4
                    else:
                        a = max(x0, -dx)
                        e = min(x1, w - dx)
                        if a < e:  # (e < 0 when the offset is wider than the picture)
                            _lower(row[a + dx:e + dx], out[a:e], pr[dx + p])
                        dx += 1
                m = -np.inf
                for x in range(x0, x1):
                    if out[x] > fl[x]:
                        m = max(m, out[x])
                worst[b] = m
        for x in range(w):
            out[x] = max(out[x], fl[x])
