"""The screened Poisson solve: assembly, then the fast transforms or multigrid-preconditioned
conjugate gradients."""

from __future__ import annotations

import numpy as np

from ..recent import Recent, digest
from .assembly import assemble_padded
from .cg import Deflated, component_mean_zero, pcg, residual_norms
from .multigrid import Multigrid
from .transforms import solve_dct, solve_dst


#: the last multigrid hierarchy (with its work arrays), by mask, boundary and lambda; a solve
#: takes it out while it runs, and building another lets every kept one go first (below), so
#: one is kept at a time. About 50 bytes a pixel (62 for the free boundary with lambda > 0):
#: 85 MB at 1655 x 1024; 512 MB keeps one up to about 3000^2.
_HIERARCHIES = Recent(2, 512 << 20)


class NonFinite(ValueError):
    """Foreground pixels of an input of the solve are not finite: ``field`` is ``"gradient"``
    (checked first) or ``"h"``, ``count`` how many pixels."""

    def __init__(self, field: str, count: int):
        super().__init__(f"{count} foreground pixels have a non-finite {field}")
        self.field = field
        self.count = count


def screened_poisson(gradient, mask=None, h=None, lam=0.0, boundary="zero", *, tol=1e-6,
                     maxiter=200, method="auto", progress=None, info=None):
    """Height z minimising equation (variational), by solving equation (screened).

    Parameters
    ----------
    gradient : (H, W, 2) array
        The target gradient g = (gx, gy) = (dz/dx, dz/dy), x to the right, y up.
    mask : (H, W) bool array, optional
        Foreground pixels (the domain Omega); None = the whole image.
    h : (H, W) array, optional
        The auxiliary function h(u, v) of equation (variational); None = 0.
    lam : float
        lambda >= 0, the weight of the h term.
    boundary : {"zero", "free"}
        ``zero``: z = 0 on the background and outside the image (Dirichlet); ``free``: natural
        boundary at the silhouette, constant fixed by h (lambda > 0) or by a zero mean of each
        4-connected foreground component (lambda = 0).
    tol : float
        Relative residual |b - A z| / |b| at which the iterative solver stops.
    maxiter : int
        Iteration limit of the iterative solver.
    method : {"auto", "transform", "multigrid"}
        ``auto`` uses the transform when the whole image is foreground, multigrid otherwise.
    progress : object with ``update(n)``, optional
        Called once per conjugate-gradient iteration.
    info : dict, optional
        Filled with ``method``, ``iterations`` and ``residual`` (relative, of the final z).

    Returns
    -------
    z : (H, W) float64 array, zero on the background.

    Raises
    ------
    NonFinite
        When a foreground pixel's gradient, or (lambda > 0) h, is not finite.
    """
    g = np.asarray(gradient)
    H, W = g.shape[:2]
    fg = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool)
    lam2 = float(lam) ** 2
    act, diag, b, (bad_g, bad_h) = assemble_padded(g, fg, h, lam, boundary)
    if bad_g or bad_h:
        raise NonFinite("gradient" if bad_g else "h", bad_g or bad_h)
    inner = (slice(1, H + 1), slice(1, W + 1))
    if method == "auto":
        method = "transform" if fg.all() else "multigrid"
    if info is None:
        info = {}
    info["method"] = method
    singular = boundary == "free" and lam2 == 0.0
    if method == "transform":
        if not fg.all():
            raise ValueError("the transform solver needs the whole image as foreground")
        x = np.zeros_like(b)
        x[inner] = solve_dst(b[inner], lam2) if boundary == "zero" else solve_dct(b[inner], lam2)
        info["iterations"] = 0
    else:
        if singular:
            # free boundary, lambda = 0: each component's equations sum to zero; remove the
            # rounding so that the system is consistent
            component_mean_zero(b, act > 0)
        # the hierarchy depends on the mask, lambda and the boundary only (act and diag are
        # made from them): the last ones are kept for the next solve of the same system with
        # another right-hand side (the studio after a beta, alpha or sigma_c change)
        key = (digest(fg), boundary, lam2)
        pre = _HIERARCHIES.take(key)
        if pre is None:
            # the kept hierarchies are let go before a new one is built: its arrays then take
            # the memory just freed, instead of pages new to the process (on a virtual machine
            # that hands freed memory back to its host, a new page's first touch cost the
            # lion's solve 0.1 to 0.3 s of system time)
            _HIERARCHIES.clear()
            mg = Multigrid(act, diag, d0=4.0 + lam2)
            pre = Deflated(mg, act, diag, lam2) if (boundary == "free" and lam2 > 0) else mg
        mg = pre.mg if isinstance(pre, Deflated) else pre
        x, hist = pcg(mg.segs, mg.chunks, diag, b, pre, tol, maxiter, progress, work=mg.work)
        extra = (pre.lab.nbytes + pre.r1.nbytes + pre.coef.nbytes
                 if isinstance(pre, Deflated) else 0)
        _HIERARCHIES.put(key, pre, mg.nbytes() + extra)
        info["iterations"] = len(hist)
        info["levels"] = len(mg.levels)
    rr, bb = residual_norms(act, diag, x, b)
    info["residual"] = float(np.sqrt(rr / bb)) if bb > 0 else 0.0
    z = x[inner]
    if singular:
        z = z.copy()
        component_mean_zero(z, fg)
    z = np.where(fg, z, 0.0)
    return z
