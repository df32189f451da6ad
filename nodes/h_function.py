"""The auxiliary base function h(u, v) of equation (variational) (the paper's section 7).

A smooth h (a ramp, Fig. head; a semisphere, Fig. golf) gives the relief a base shape; a step
function over a label image (Fig. grape, Fig. flower) gives it layers ("layered stylization").
The solve pulls z toward h with weight lambda^2.
"""

from __future__ import annotations

import numpy as np

from graph.errors import InputDataError, ParamError
from graph.node import Choice, Float, In, Int, List, Out, declare
from graph.types import ANY

from .imageio import grey
from .rects import point_pixels

KINDS = ("constant", "ramp", "dome", "steps", "image")


def _masked_blur(h, sigma, mask):
    from .filters import gaussian

    if mask is None:
        return gaussian(h, sigma, mode="nearest")
    w = mask.astype(np.float64)
    num = gaussian(np.where(mask, h, 0.0), sigma, mode="constant")
    den = gaussian(w, sigma, mode="constant")
    return np.where(den > 1e-12, num / np.maximum(den, 1e-12), 0.0)


def h_function(shape, kind="constant", *, value=0.0, angle=0.0, low=0.0, high=1.0, center=None,
               radius=None, height=1.0, levels=(), scale=1.0, blur=0.0, labels=None, image=None,
               mask=None):
    """The auxiliary function h(u, v) of equation (variational), in pixel units.

    Parameters
    ----------
    shape : (H, W)
    kind : {"constant", "ramp", "dome", "steps", "image"}
        constant: ``value``. ramp: from ``low`` to ``high`` along the direction ``angle``
        (degrees, 0 = toward +x, 90 = toward +y = up), spanning the foreground's extent along
        that direction (the whole image without a mask). dome: the paper's semisphere
        ``height * sqrt(1 - r^2 / radius^2)`` inside ``radius``, 0 outside, with r measured from
        ``center`` = [column, row] in pixels from the top-left corner of the image (pixel centres
        at +0.5; or ``{"frac": [x, y]}``, fractions of the width and height; default the image
        centre; default radius min(W, H) / 2). steps: ``levels[k]``
        on pixels of label k (``levels`` empty: ``k * height``). image: ``scale`` times the grey
        image (Rec. 601 luma of an RGB image; bright = high).
    blur : float
        Gaussian blur sigma in pixels, 0 = none. With a mask the blur is normalised inside it
        (background values do not leak in).
    labels, image : arrays for ``steps`` and ``image``.
    mask : (H, W) bool, optional
        Where given, h is 0 on the background.

    Returns
    -------
    h : (H, W) float64 array
    """
    H, W = shape
    if kind == "constant":
        h = np.full((H, W), float(value))
    elif kind == "ramp":
        a = np.deg2rad(angle)
        x = np.arange(W) + 0.5
        y = -(np.arange(H) + 0.5)  # y up
        s = np.cos(a) * x[None, :] + np.sin(a) * y[:, None]
        sel = s[mask] if (mask is not None and mask.any()) else s
        lo, hi = float(sel.min()), float(sel.max())
        # within 0..1 where it is kept: on the mask (the rest is set to 0 below, and the
        # masked blur reads the mask only), or everywhere without one
        t = (s - lo) / (hi - lo) if hi > lo else np.full((H, W), 0.5)
        h = low + (high - low) * t
    elif kind == "dome":
        cx, cy = ((W / 2.0, H / 2.0) if center is None
                  else point_pixels(center, (H, W), integer=False))
        R = min(W, H) / 2.0 if radius is None else float(radius)
        x = np.arange(W) + 0.5
        y = np.arange(H) + 0.5
        r2 = (x[None, :] - cx) ** 2 + (y[:, None] - cy) ** 2
        h = height * np.sqrt(np.clip(1.0 - r2 / (R * R), 0.0, None))
    elif kind == "steps":
        if labels is None:
            raise InputDataError("kind steps needs a labels input", field="labels")
        lab = np.asarray(labels)
        sel = lab[mask] if mask is not None else lab
        if sel.size and sel.min() < 0:
            raise InputDataError("labels must be >= 0", field="labels")
        k = int(sel.max()) + 1 if sel.size else 1
        if len(levels) == 0:
            lv = np.arange(k, dtype=np.float64) * height
        else:
            if len(levels) < k:
                raise InputDataError(f"{len(levels)} levels for labels 0..{k - 1}: give one "
                                     f"level per label", field="levels")
            lv = np.asarray(levels, np.float64)
        h = lv[np.clip(lab, 0, len(lv) - 1)]
    elif kind == "image":
        if image is None:
            raise InputDataError("kind image needs an image input", field="image")
        h = float(scale) * grey(image, np.float64)
    else:
        raise ValueError(f"unknown kind {kind!r}")
    if blur > 0:
        h = _masked_blur(h, blur, mask)
    if mask is not None:
        h = np.where(mask, h, 0.0)
    return h


def _check_h_function(params, inputs):
    """Plan-time check: the inputs each kind needs, a size when nothing is connected."""
    kind = params.get("kind", "constant")
    if kind == "steps" and "labels" not in inputs:
        raise ParamError("kind steps needs the labels input connected", field="labels")
    if kind == "image" and "image" not in inputs:
        raise ParamError("kind image needs the image input connected", field="image")
    if not inputs:
        for name in ("width", "height_px"):
            if not params.get(name):
                raise ParamError("with no input connected, width and height_px (> 0) give "
                                 "the size", field=name)


#: bound of every height-valued param (pixel units)
H = 1e6

@declare(
    "h_function", version="1", check=_check_h_function,
    inputs=[In("like", ANY, optional=True,
               doc="any map (normals, height, mask, ...): h takes its H x W"),
            In("labels", "labels", optional=True, doc="labels for kind steps"),
            In("image", "image", optional=True, doc="grey image for kind image"),
            In("mask", "mask", optional=True, doc="h = 0 outside; ramp spans its extent")],
    outputs=[Out("height", "height", doc="h(u, v) in pixel units")],
    params=[Choice("kind", "constant", KINDS, "constant, ramp, dome, steps or image"),
            Float("value", 0.0, "constant: the value", ge=-H, le=H),
            Float("angle", 0.0, "ramp: direction in degrees, 0 = toward +x, 90 = up",
                  ge=-360, le=360),
            Float("low", 0.0, "ramp: value at the start", ge=-H, le=H),
            Float("high", 1.0, "ramp: value at the end", ge=-H, le=H),
            List("center", None, "dome: [column, row] px or {frac: [x, y]} (default the "
                 "image centre)", length=2, nullable=True, frac=True, ge=-1e6, le=1e6),
            Float("radius", None, "dome: radius px (default min(W, H) / 2)", gt=0, le=1e6,
                  nullable=True),
            Float("height", 1.0, "dome: height at the centre; steps without levels: step",
                  ge=-H, le=H),
            List("levels", [], "steps: height of each label 0..K-1", ge=-H, le=H,
                 max_items=256),
            Float("scale", 1.0, "image: height of white", ge=-H, le=H),
            Float("blur", 0.0, "Gaussian blur sigma px (0 = none)", ge=0, le=1000),
            Int("width", 0, "width px when no input is connected", ge=0, le=16384),
            Int("height_px", 0, "height px when no input is connected", ge=0, le=16384)],
)
def h_function_node(like, labels, image, mask, kind, value, angle, low, high, center, radius,
                    height, levels, scale, blur, width, height_px, ctx):
    """The auxiliary base function h(u, v) of equation (variational)."""
    if like is not None:
        shp = getattr(like, "shape", None)
        if shp is None or len(shp) < 2 or min(shp[:2]) < 1:
            raise InputDataError(f"needs a map (an H x W array) to take its size from, got "
                                 f"{type(like).__name__}", field="like")
    shape = next((tuple(a.shape[:2]) for a in (like, labels, image, mask) if a is not None),
                 None)
    if shape is None:
        if width > 0 and height_px > 0:
            shape = (height_px, width)
        else:
            raise InputDataError("connect an input (like, labels, image or mask) or set width "
                                 "and height_px", field="like")
        limit = ctx.max_pixels
        if width * height_px > limit:
            raise InputDataError(f"{width} x {height_px} is {width * height_px} pixels, more "
                                 f"than the limit of {limit}", field="width")
    return h_function(shape, kind, value=value, angle=angle, low=low, high=high, center=center,
                      radius=radius, height=height, levels=levels or (), scale=scale, blur=blur,
                      labels=labels, image=image, mask=mask).astype(np.float32)
