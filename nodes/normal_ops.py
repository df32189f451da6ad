"""Normal image editing of section 4 of the paper: detail tuning, detail transfer, regional
editing, selection, and normals from heights, built on the operators of
:mod:`nodes.normal_algebra`.

Detail tuning and the smooth regional edit run as compiled per-pixel kernels (numba, through
:mod:`nodes.jit`: nothing is compiled or imported until a node calls them; parallel over
rows), one pass over the pixels in float64 with no temporaries. The kernels evaluate the same
formulas in the same order as the numpy expressions they stand for
(tests/nodes/test_normal_ops_kernels.py keeps those as the reference), so the results are
equal to float32 rounding. What the studio asks again after each upstream change is kept in
process (:mod:`nodes.recent`, by content): theta_m of the last detail images (a new beta or
gamma does not look for the maximum again) and the soft weight of the last masks (a new
sigma_c upstream does not blur the same mask again); the search for theta_m computes the
exact angle only of pixels not already below the running maximum (a sign test, no arc
tangent).
"""

from __future__ import annotations

import math

import numpy as np

from graph.errors import InputDataError, ParamError
from graph.node import Bool, Choice, Float, In, List, Out, declare

from .bilateral import TooCostly, bilateral_filter
from .blur import radius
from .jit import njit, prange
from .normal_algebra import FG_EPS, azimuth, finish, ominus, oplus, unit64
from .recent import Recent, digest
from .rects import is_frac, point_pixels, rect_pixels

# ------------------------------------------------------------------------------ detail tuning


@njit(cache=True, inline="always")
def _unit(x, y, z):
    """:func:`nodes.normal_algebra.unit64` of one vector: (ux, uy, uz, foreground)."""
    x, y, z = np.float64(x), np.float64(y), np.float64(z)
    n = math.sqrt(x * x + y * y + z * z)
    if n > FG_EPS and n < math.inf:  # finite and long enough (NaN fails both)
        return x / n, y / n, z / n, True
    return 0.0, 0.0, 0.0, False


@njit(cache=True, inline="always")
def _finish(x, y, z, fg, out, i, j):
    """:func:`nodes.normal_algebra.finish` of one vector, written to out[i, j] (float32)."""
    n = math.sqrt(x * x + y * y + z * z)
    if fg and n > 1e-12 and n < math.inf:
        out[i, j, 0] = x / n
        out[i, j, 1] = y / n
        out[i, j, 2] = z / n
    else:
        out[i, j, 0] = 0.0
        out[i, j, 1] = 0.0
        out[i, j, 2] = 0.0


@njit(cache=True)  # one thread: a short pass; parallel=True compiles 2-3x longer
def _theta_max(d):
    """The largest angle from z0 over the foreground (0 without foreground)."""
    row = np.zeros(d.shape[0])
    for i in prange(d.shape[0]):
        tm, c, s = 0.0, 1.0, 0.0  # the row's maximum so far, its cosine and sine
        for j in range(d.shape[1]):
            ux, uy, uz, fg = _unit(d[i, j, 0], d[i, j, 1], d[i, j, 2])
            if not fg:
                continue
            # sin(theta - tm) = rho cos(tm) - uz sin(tm) < 0 means theta < tm: such a pixel
            # cannot be the maximum, and only the others pay for the exact angle (the margin
            # is far above the rounding of this test, so the maximum found is the exact one)
            if math.sqrt(ux * ux + uy * uy) * c - uz * s < -1e-12:
                continue
            th = math.atan2(math.hypot(ux, uy), uz)
            if th > tm:
                tm, c, s = th, math.cos(th), math.sin(th)
        row[i] = tm
    return row.max() if row.size else 0.0


@njit(cache=True, parallel=True)
def _tune(d, beta, gamma, tm, out):
    """out = R(theta) of every pixel (see :func:`tune_detail`); tm = 0: the unit normals."""
    bt = beta * tm
    for i in prange(d.shape[0]):
        for j in range(d.shape[1]):
            ux, uy, uz, fg = _unit(d[i, j, 0], d[i, j, 1], d[i, j, 2])
            if not fg:
                _finish(0.0, 0.0, 0.0, False, out, i, j)
                continue
            if tm <= 0.0:
                _finish(ux, uy, uz, True, out, i, j)
                continue
            rho = math.hypot(ux, uy)
            theta = math.atan2(rho, uz)
            new = min(max(bt * (theta / tm) ** gamma, 0.0), math.pi)
            if rho > 0.0:
                cx, cy = ux / rho, uy / rho
            else:  # no azimuth: the fixed direction +x (see normal_algebra.azimuth)
                cx, cy = 1.0, 0.0
            s = math.sin(new)
            _finish(s * cx, s * cy, math.cos(new), True, out, i, j)


_THETA_MAX = Recent(4)  # theta_m of the last detail images, by content


def tune_detail(detail: np.ndarray, beta: float = 1.0, gamma: float = 1.0,
                theta_max: float = 0.0) -> np.ndarray:
    """Rescale the rotation angle of detail normals, R(theta) of equation (rescale).

    theta = angle of the detail normal from z0; theta' = beta * theta_m * (theta/theta_m)^gamma,
    clamped to [0, pi]; the azimuth atan2(ny, nx) is kept.

    Parameters
    ----------
    detail : (H, W, 3) array
    beta, gamma : float
        Gain and exponent (the paper uses values between 0 and 2).
    theta_max : float
        theta_m in radians; 0 = the maximum of theta over the foreground.

    Returns
    -------
    (H, W, 3) float32, background zero.
    """
    d = _pixels(detail)
    if theta_max > 0:
        tm = float(theta_max)
    else:  # the image's own maximum, kept for the next call on the same detail (a new beta)
        key = digest(d)
        tm = _THETA_MAX.get(key)
        if tm is None:
            tm = float(_theta_max(d))
            _THETA_MAX.put(key, tm, 0)
    out = np.empty(d.shape, np.float32)
    _tune(d, float(beta), float(gamma), tm, out)
    return out.reshape(np.shape(detail))


def _pixels(normals) -> np.ndarray:
    """A C-contiguous (H, W, 3) view of (H, W, 3) or (N, 3) normals, float32 or float64."""
    v = np.asarray(normals)
    if v.dtype not in (np.float32, np.float64):
        v = v.astype(np.float64)
    if v.ndim == 2:
        v = v[None]
    if v.ndim != 3 or v.shape[-1] != 3:
        raise ValueError(f"normals must be (H, W, 3), got shape {v.shape}")
    return np.ascontiguousarray(v)


# ------------------------------------------------------------------------------ selection

_WEIGHTS = Recent(2, 128 << 20)  # the last soft weights, by mask and feather (read-only)


def _soft_weight(mask: np.ndarray, feather: float) -> np.ndarray:
    """1 inside the mask, 0 outside; with ``feather`` > 0 a Gaussian ramp (sigma = feather px)
    across the border. A read-only array; the last two are kept (:mod:`nodes.recent`): the
    studio asks again for the same mask's weight after every upstream change."""
    m = np.asarray(mask, dtype=np.float64)
    if feather <= 0:
        return m
    key = (digest(np.asarray(mask, dtype=bool)), float(feather))
    w = _WEIGHTS.get(key)
    if w is None:
        from .filters import gaussian

        w = np.clip(gaussian(m, feather, mode="nearest"), 0.0, 1.0)
        w.setflags(write=False)
        _WEIGHTS.put(key, w, w.nbytes)
    return w


def _blend(a_u, fa, b_u, fb, w, hard):
    """normalize(w a + (1 - w) b) where both are foreground; otherwise the hard choice."""
    mix = w[..., None] * a_u + (1.0 - w[..., None]) * b_u
    length = np.sqrt(np.sum(mix * mix, axis=-1))
    chosen = np.where(hard[..., None], a_u, b_u)
    chosen_fg = np.where(hard, fa, fb)
    both = fa & fb & (length > 1e-6)
    out = np.where(both[..., None], mix / np.where(both, length, 1.0)[..., None], chosen)
    return finish(out, chosen_fg)


def select(a: np.ndarray, b: np.ndarray, mask: np.ndarray, feather: float = 0.0) -> np.ndarray:
    """``a`` inside the mask, ``b`` outside (the layer blending of section 4.2).

    With ``feather`` > 0 the mask is blurred by a Gaussian of sigma ``feather`` pixels and the two
    normals are blended as normalize(w a + (1 - w) b) where both are foreground; the foreground
    of the result is that of the hard selection.
    """
    a_u, fa = unit64(a)
    b_u, fb = unit64(b)
    hard = np.asarray(mask, dtype=bool)
    w = _soft_weight(hard, feather)
    return _blend(a_u, fa, b_u, fb, w, hard)


# ------------------------------------------------------------------------------ detail transfer

def _rect(rect, shape, field):
    x, y, w, h = (int(v) for v in rect)
    if w <= 0 or h <= 0:
        raise InputDataError(f"rectangle {list(rect)} has no area", field=field)
    if x < 0 or y < 0 or x + w > shape[1] or y + h > shape[0]:
        raise InputDataError(f"rectangle [x, y, w, h] = {list(rect)} leaves the "
                             f"{shape[1]} x {shape[0]} image", field=field)
    return x, y, w, h


def transfer_patch(base: np.ndarray, detail: np.ndarray, patch_mask: np.ndarray | None = None,
                   source=None, target=(0, 0), mode: str = "transfer") -> np.ndarray:
    """Detail transferring (section 4.3): place a patch of ``detail`` on ``base``.

    Parameters
    ----------
    base, detail : (H, W, 3) arrays
    patch_mask : (H, W) bool, optional
        Which pixels of the detail image belong to the patch (in detail coordinates); default:
        the detail's foreground.
    source : [x, y, w, h], {"frac": [x, y, w, h]} or None
        Patch rectangle in the detail image (column, row of the top-left corner, width, height;
        in pixels, or as fractions 0..1 of the detail image, see :mod:`nodes.rects`);
        None = the whole detail image.
    target : [x, y] or {"frac": [x, y]}
        Where the patch's top-left corner goes in the base image (pixels, or fractions of the
        base image). The part of the patch that falls outside the base is dropped.
    mode : {"transfer", "overlay"}
        transfer: patch (+) base, equation (oplus) (the detail grows along the base);
        overlay: the patch normals replace the base (the earlier cut-and-paste).

    Returns
    -------
    (H, W, 3) float32
    """
    hb, wb = base.shape[:2]
    if source is None:
        sx, sy, sw, sh = 0, 0, detail.shape[1], detail.shape[0]
    else:
        sx, sy, sw, sh = _rect(rect_pixels(source, detail.shape), detail.shape, "source")
    tx, ty = point_pixels(target, base.shape)
    # clip the target rectangle to the base image
    x0, y0 = max(tx, 0), max(ty, 0)
    x1, y1 = min(tx + sw, wb), min(ty + sh, hb)
    if x1 <= x0 or y1 <= y0:
        raise InputDataError(f"target {[tx, ty]} puts the {sw} x {sh} patch outside the "
                             f"{wb} x {hb} base image", field="target")
    src = np.s_[sy + (y0 - ty):sy + (y1 - ty), sx + (x0 - tx):sx + (x1 - tx)]
    dst = np.s_[y0:y1, x0:x1]
    d_u, d_fg = unit64(detail[src])
    use = d_fg if patch_mask is None else (d_fg & np.asarray(patch_mask, bool)[src])
    out = np.array(base, dtype=np.float32, copy=True)
    if mode == "transfer":
        planted = oplus(d_u, out[dst])
        region = out[dst]
        region[use] = planted[use]
    elif mode == "overlay":
        region = out[dst]
        region[use] = d_u[use].astype(np.float32)
    else:
        raise ValueError(f"unknown mode {mode!r}")
    return out


# ------------------------------------------------------------------------------ regional edits

def region_mask(shape, mask=None, region=None) -> np.ndarray:
    """The edited region: ``mask`` (or everything) intersected with the rectangle ``region``
    [x, y, w, h] (pixels, or ``{"frac": [x, y, w, h]}`` fractions of the image) when given
    (clipped to the image)."""
    m = np.ones(shape, bool) if mask is None else np.asarray(mask, bool).copy()
    if region is not None:  # clipped to the image; a rectangle that misses it is an error
        x, y, w, h = rect_pixels(region, shape)
        x0, y0 = max(x, 0), max(y, 0)
        x1, y1 = min(x + w, shape[1]), min(y + h, shape[0])
        if w <= 0 or h <= 0 or x1 <= x0 or y1 <= y0:
            raise InputDataError(f"rectangle [x, y, w, h] = {list(region)} does not overlap "
                                 f"the {shape[1]} x {shape[0]} image", field="region")
        r = np.zeros(shape, bool)
        r[y0:y1, x0:x1] = True
        m &= r
    return m


def flatten(normals: np.ndarray, strength) -> np.ndarray:
    """Turn normals toward z0 = (0, 0, 1): the angle from z0 is multiplied by (1 - strength),
    the azimuth kept. ``strength`` is a scalar or an H x W array in [0, 1]. A normal with no
    azimuth (theta = pi, n = (0, 0, -1)) turns through +x, so it stays a unit vector."""
    u, fg = unit64(normals)
    rho = np.hypot(u[..., 0], u[..., 1])
    theta = np.arctan2(rho, u[..., 2])
    new = theta * (1.0 - np.clip(strength, 0.0, 1.0))
    cx, cy = azimuth(u, rho)
    s = np.sin(new)
    out = np.stack([s * cx, s * cy, np.cos(new)], axis=-1)
    return finish(out, fg)


def edit_region(normals: np.ndarray, mask: np.ndarray | None = None, op: str = "smooth",
                sigma: float = 8.0, strength: float = 1.0, blend: float = 4.0,
                sigma_s: float = 0.9, region=None) -> np.ndarray:
    """Partial editing of a normal image inside a region (section 4.2, Fig. mixture c).

    Parameters
    ----------
    normals : (H, W, 3) array
    mask : (H, W) bool, optional
        Region to edit; None = the whole image (then ``region`` usually limits it).
    op : {"smooth", "flatten"}
        smooth: edge-aware smoothing, the bilateral filter N_Sigma with sigma_c = ``sigma``;
        flatten: turn the normals toward (0, 0, 1) by ``strength``.
    sigma : float
        Spatial sigma of the smoothing, pixels.
    strength : float
        0..1, how much of the edit is applied.
    blend : float
        Width (Gaussian sigma, px) of the transition at the region's border; 0 = hard.
    sigma_s : float
        Range sigma of the smoothing.
    region : [x, y, w, h], {"frac": [x, y, w, h]} or None
        A rectangle intersected with the mask (handy when no mask is connected), in pixels or
        as fractions 0..1 of the picture.

    Returns
    -------
    (H, W, 3) float32, background unchanged (zero).
    """
    m = region_mask(normals.shape[:2], mask, region)
    if not m.any():
        raise InputDataError("the region to edit is empty", field="mask")
    w = _soft_weight(m, blend) * float(strength)
    if op == "flatten":
        u, fg = unit64(normals)
        edited = flatten(u, w)
        # pixels the edit does not reach are passed through bit for bit
        return np.where((w > 0)[..., None], edited, np.asarray(normals, dtype=np.float32))
    if op != "smooth":
        raise ValueError(f"unknown op {op!r}")
    v = _pixels(normals)
    # the filter is needed where w > 0 only: filter that box grown by the window radius
    # (identical there to filtering the whole image)
    reached = w > 0
    rows, cols = np.flatnonzero(reached.any(axis=1)), np.flatnonzero(reached.any(axis=0))
    r = radius(sigma)
    y0, y1 = max(0, rows[0] - r), min(w.shape[0], rows[-1] + r + 1)
    x0, x1 = max(0, cols[0] - r), min(w.shape[1], cols[-1] + r + 1)
    crop = np.empty((y1 - y0, x1 - x0, 3), np.float32)
    _unit_crop(v, y0, x0, crop)
    try:
        filtered = np.ascontiguousarray(bilateral_filter(crop, sigma, sigma_s))
    except TooCostly as exc:
        exc.field = "sigma"  # this edit's name for the spatial sigma
        raise
    out = np.empty(v.shape, np.float32)
    _smooth_blend(v, filtered, y0, x0, np.ascontiguousarray(w, dtype=np.float64), out)
    return out


@njit(cache=True)  # one thread: a short pass; parallel=True compiles 2-3x longer
def _unit_crop(v, y0, x0, crop):
    """crop = the unit normals (float32, background 0) of v[y0:, x0:] (crop's size)."""
    for i in prange(crop.shape[0]):
        for j in range(crop.shape[1]):
            ux, uy, uz, fg = _unit(v[y0 + i, x0 + j, 0], v[y0 + i, x0 + j, 1],
                                   v[y0 + i, x0 + j, 2])
            crop[i, j, 0] = ux
            crop[i, j, 1] = uy
            crop[i, j, 2] = uz


@njit(cache=True, parallel=True)
def _smooth_blend(v, filtered, y0, x0, w, out):
    """The smooth edit of :func:`edit_region` from the filtered crop, per pixel: where w > 0,
    normalize(w s + (1 - w) u) of the unit filtered normal s and the unit input u where both
    are foreground (the choice of w >= 0.5 otherwise, as :func:`_blend`), a foreground pixel
    whose filtered sum cancelled keeping its own normal; elsewhere the input bit for bit."""
    for i in prange(v.shape[0]):
        for j in range(v.shape[1]):
            wij = w[i, j]
            if not wij > 0.0:
                out[i, j, 0] = v[i, j, 0]
                out[i, j, 1] = v[i, j, 1]
                out[i, j, 2] = v[i, j, 2]
                continue
            ux, uy, uz, fg = _unit(v[i, j, 0], v[i, j, 1], v[i, j, 2])
            fi, fj = i - y0, j - x0
            sx, sy, sz, sfg = _unit(filtered[fi, fj, 0], filtered[fi, fj, 1],
                                    filtered[fi, fj, 2])
            if fg and not sfg:  # cancelled: keep the pixel's own normal
                sx, sy, sz, sfg = ux, uy, uz, True
            hard = wij >= 0.5
            mx = wij * sx + (1.0 - wij) * ux
            my = wij * sy + (1.0 - wij) * uy
            mz = wij * sz + (1.0 - wij) * uz
            length = math.sqrt(mx * mx + my * my + mz * mz)
            ofg = sfg if hard else fg
            if sfg and fg and length > 1e-6:
                _finish(mx / length, my / length, mz / length, ofg, out, i, j)
            elif hard:
                _finish(sx, sy, sz, ofg, out, i, j)
            else:
                _finish(ux, uy, uz, ofg, out, i, j)


# ------------------------------------------------------------------------------ heights

def height_to_normals(height: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Normals of a height field, n = normalize(-dz/dx, -dz/dy, 1) (docs/conventions.md).

    Central differences where both neighbours are foreground, one-sided differences at the
    silhouette and the image border, 0 where a pixel has no foreground neighbour along an axis.
    The y axis points up (toward row 0), so dz/dy = -(dz/drow). Non-finite heights count as
    background.
    """
    z = np.asarray(height, dtype=np.float64)
    fg = np.isfinite(z)
    if mask is not None:
        fg &= np.asarray(mask, bool)
    z = np.where(fg, z, 0.0)

    def deriv(axis):
        zp = np.zeros_like(z)
        zm = np.zeros_like(z)
        fp = np.zeros_like(fg)
        fm = np.zeros_like(fg)
        sl = [slice(None)] * 2
        sl_hi = list(sl)
        sl_lo = list(sl)
        sl_hi[axis] = slice(1, None)
        sl_lo[axis] = slice(None, -1)
        zp[tuple(sl_lo)] = z[tuple(sl_hi)]  # z at index + 1
        fp[tuple(sl_lo)] = fg[tuple(sl_hi)]
        zm[tuple(sl_hi)] = z[tuple(sl_lo)]  # z at index - 1
        fm[tuple(sl_hi)] = fg[tuple(sl_lo)]
        both = fp & fm
        return np.where(both, (zp - zm) / 2.0,
                        np.where(fp, zp - z, np.where(fm, z - zm, 0.0)))

    dzdx = deriv(1)
    dzdy = -deriv(0)
    n = np.stack([-dzdx, -dzdy, np.ones_like(z)], axis=-1)
    return finish(n, fg)


# ------------------------------------------------------------------------------ nodes

def _check_rect(params, name, *, inside):
    """Plan-time check of a [x, y, w, h] rectangle param: a positive size, and with ``inside``
    a top-left corner that is not left of or above the image."""
    rect = params.get(name)
    if rect is None or is_frac(rect):  # a fraction rectangle was checked with its param
        return
    x, y, w, h = rect
    if w <= 0 or h <= 0:
        raise ParamError(f"rectangle [x, y, w, h] = {list(rect)} needs w > 0 and h > 0",
                         field=name)
    if inside and (x < 0 or y < 0):
        raise ParamError(f"rectangle [x, y, w, h] = {list(rect)} starts outside the image "
                         f"(x and y must be >= 0)", field=name)


def _check_transfer(params, inputs):
    _check_rect(params, "source", inside=True)


def _check_edit_region(params, inputs):
    _check_rect(params, "region", inside=False)


#: bounds of the declarations: pixel coordinates and Gaussian widths (a kernel wider than the
#: picture is clipped to it, see nodes.filters)
PX = 1_000_000
SIGMA_PX = 1000.0

@declare("subtract", version="1",
         inputs=[In("a", "normals"), In("b", "normals")],
         outputs=[Out("normals", "normals")])
def subtract_node(a, b, ctx):
    """a (-) b: the deviation of a from b, equation (ominus)."""
    return ominus(a, b)


@declare("compose", version="1",
         inputs=[In("detail", "normals"), In("base", "normals")],
         outputs=[Out("normals", "normals")])
def compose_node(detail, base, ctx):
    """detail (+) base: the detail planted on the base, equation (oplus)."""
    return oplus(detail, base)


@declare("tune_detail", version="1",
         inputs=[In("detail", "normals")],
         outputs=[Out("detail", "normals")],
         params=[Float("beta", 1.0, "gain of the detail angle", ge=0, le=100),
                 Float("gamma", 1.0, "exponent of the detail angle (< 1 boosts small details)",
                       ge=0.01, le=100),
                 Float("theta_max", 0.0, "theta_m in radians (0 = the image's maximum)",
                       ge=0, le=np.pi)])
def tune_detail_node(detail, beta, gamma, theta_max, ctx):
    """Rescale detail angles: theta' = beta theta_m (theta/theta_m)^gamma, equation (rescale)."""
    return tune_detail(detail, beta, gamma, theta_max)


@declare("transfer_patch", version="1", check=_check_transfer,
         inputs=[In("base", "normals"), In("detail", "normals"),
                 In("patch_mask", "mask", optional=True,
                    doc="pixels of the detail image that form the patch")],
         outputs=[Out("normals", "normals")],
         params=[List("source", None, "patch rectangle [x, y, w, h] in the detail image, px "
                      "or {frac: [x, y, w, h]} (null = all of it)", item="int", length=4,
                      nullable=True, frac=True, ge=-PX, le=PX),
                 List("target", [0, 0], "top-left corner [x, y] of the patch in the base, px "
                      "or {frac: [x, y]}", item="int", length=2, frac=True, ge=-PX, le=PX),
                 Choice("mode", "transfer", ["transfer", "overlay"],
                        "transfer: patch (+) base; overlay: the patch replaces the base")])
def transfer_patch_node(base, detail, patch_mask, source, target, mode, ctx):
    """Plant a detail patch on a base normal image (transfer) or paste it (overlay)."""
    return transfer_patch(base, detail, patch_mask, source, target, mode)


@declare("edit_region", version="1", check=_check_edit_region,
         inputs=[In("normals", "normals"),
                 In("mask", "mask", optional=True,
                    doc="region to edit; unconnected = the whole image (see region)")],
         outputs=[Out("normals", "normals")],
         params=[Choice("op", "smooth", ["smooth", "flatten"],
                        "smooth: edge-aware smoothing; flatten: turn toward (0, 0, 1)"),
                 Float("sigma", 8.0, "spatial sigma of the smoothing, px", gt=0, le=500),
                 Float("strength", 1.0, "how much of the edit is applied", ge=0, le=1),
                 Float("blend", 4.0, "width (Gaussian sigma, px) of the transition at the "
                       "region border", ge=0, le=SIGMA_PX),
                 Float("sigma_s", 0.9, "range sigma of the smoothing", ge=0.01, le=100),
                 List("region", None, "rectangle [x, y, w, h] intersected with the mask, px "
                      "or {frac: [x, y, w, h]} (null = no limit)", item="int", length=4,
                      nullable=True, frac=True, ge=-PX, le=PX),
                 Bool("invert", False, "edit outside the region instead")])
def edit_region_node(normals, mask, op, sigma, strength, blend, sigma_s, region, invert, ctx):
    """Smooth or flatten the normals inside a region, blended at its border (Fig. mixture c)."""
    if invert:
        mask = ~region_mask(normals.shape[:2], mask, region)
        region = None
    return edit_region(normals, mask, op, sigma, strength, blend, sigma_s, region)


@declare("select", version="1",
         inputs=[In("a", "normals"), In("b", "normals"), In("mask", "mask")],
         outputs=[Out("normals", "normals")],
         params=[Float("feather", 0.0, "Gaussian sigma (px) of the soft transition (0 = hard)",
                       ge=0, le=SIGMA_PX)])
def select_node(a, b, mask, feather, ctx):
    """a inside the mask, b outside, optionally feathered."""
    return select(a, b, mask, feather)


@declare("height_to_normals", version="1",
         inputs=[In("height", "height"), In("mask", "mask", optional=True)],
         outputs=[Out("normals", "normals")])
def height_to_normals_node(height, mask, ctx):
    """Normals of a height field, n = normalize(-dz/dx, -dz/dy, 1), central differences."""
    return height_to_normals(height, mask)
