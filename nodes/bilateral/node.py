"""The ``bilateral_split`` node (docs/nodes.md): a normal image's base and detail layers."""

from __future__ import annotations

from graph.node import Choice, Float, In, Out, declare

from .cost import MAX_DEGREE, degree_for
from .evaluate import series_steps
from .filtering import bilateral_split


@declare("bilateral_split", version="1",
         inputs=[In("normals", "normals")],
         outputs=[Out("base", "normals", "bilateral-filtered normals (large-scale shape)"),
                  Out("detail", "normals", "normals (-) base (small-scale detail)")],
         params=[Float("sigma_c", 3.0, "spatial sigma in pixels (window ceil(3 sigma_c))",
                       gt=0, le=500),
                 Float("sigma_s", 0.9, "range sigma on the distance between unit normals",
                       ge=0.01, le=100),
                 Float("pre_sigma_c", 0.0, "denoise the input first with this spatial sigma "
                       "(0 = off)", ge=0, le=500),
                 Float("pre_sigma_s", 0.9, "range sigma of the denoising pass", ge=0.01,
                       le=100),
                 Choice("method", "auto", ["auto", "series", "direct"],
                        "series: fast polynomial expansion (within 0.1 deg); direct: exact sum")])
def bilateral_split_node(normals, sigma_c, sigma_s, pre_sigma_c, pre_sigma_s, method, ctx):
    """Split normals into a base layer (bilateral filter) and a detail layer (normals (-) base).
    """
    h, w = normals.shape[:2]
    steps = _strip_count(h, w, sigma_s, sigma_c, method)
    if pre_sigma_c > 0:  # the denoising pass first, with its own sigmas and so its own steps
        steps += _strip_count(h, w, pre_sigma_s, pre_sigma_c, method)
    with ctx.progress(steps, "bilateral filter") as bar:
        base, detail = bilateral_split(normals, sigma_c, sigma_s, pre_sigma_c, pre_sigma_s,
                                       method, bar)
    return {"base": base, "detail": detail}


def _strip_count(h, w, sigma_s, sigma_c, method="auto"):
    """Progress steps of one filter pass on an h x w picture: one per parity group and strip
    (``evaluate.series_steps``), or one for the exact sums (the ``direct`` method, or ``auto``
    past ``MAX_DEGREE``)."""
    k, coeffs, _ = degree_for(sigma_s, sigma_c)
    if method == "direct" or (method == "auto" and k > MAX_DEGREE):
        return 1
    return series_steps(h, w, sigma_c, coeffs)
