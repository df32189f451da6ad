"""The ``solve`` node."""

from __future__ import annotations

from contextlib import nullcontext

import numpy as np

from graph.errors import InputDataError
from graph.node import Choice, Float, In, Int, Out, declare

from .poisson import NonFinite, screened_poisson


@declare(
    "solve", version="1",
    inputs=[In("gradient", "gradient", doc="target gradient g = (dz/dx, dz/dy)"),
            In("h", "height", optional=True, doc="auxiliary function h(u, v); absent = 0"),
            In("mask", "mask", optional=True, doc="foreground; absent = the whole image")],
    outputs=[Out("height", "height", doc="relief height z, 0 on the background")],
    params=[Float("lambda", 0.0, "weight of the (z - h)^2 term", ge=0, le=1e6),
            Choice("boundary", "zero", ["zero", "free"],
                   "zero: z = 0 on the background and outside the image; free: natural boundary"),
            Float("tol", 1e-6, "relative residual at which the iterative solver stops",
                  gt=0, lt=1),
            Int("maxiter", 200, "iteration limit of the iterative solver", ge=1,
                le=100_000)],
)
def solve_node(gradient, h, mask, lambda_, boundary, tol, maxiter, ctx):
    """Height from a gradient field: the screened Poisson equation (screened), any mask."""
    fg = np.ones(gradient.shape[:2], bool) if mask is None else mask
    if not fg.any():
        raise InputDataError("the mask has no foreground pixels", field="mask")
    size = gradient.shape[:2]
    for name, value in (("mask", mask), ("h", h)):
        if value is not None and np.shape(value)[:2] != size:
            raise InputDataError(f"{name} is {np.shape(value)[1]} x {np.shape(value)[0]}, the "
                                 f"gradient {size[1]} x {size[0]}", field=name)
    info = {}
    try:
        with nullcontext() if fg.all() else ctx.progress(maxiter, "solve") as bar:
            z = screened_poisson(gradient, mask, h, lambda_, boundary, tol=tol,
                                 maxiter=maxiter, progress=bar, info=info)
    except NonFinite as exc:  # the assembly counts them, before any iteration
        what = "the gradient" if exc.field == "gradient" else "h"
        raise InputDataError(f"{what} has non-finite values on the foreground",
                             field=exc.field) from None
    if info["residual"] > max(10 * tol, 1e-5):
        ctx.warn(f"solve stopped after {info['iterations']} iterations at relative residual "
                 f"{info['residual']:.2g} (tol {tol:g})")
    return z.astype(np.float32)
