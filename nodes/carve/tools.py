"""Cutting tools: the shape of a 3-axis machine's bit, as a height above its tip.

A tool is radially symmetric about its axis. ``profile(r)`` is the height of its cutting surface
above the tip at distance ``r`` from the axis, for ``r <= radius``; beyond its radius the tool is
a cylinder and reaches nothing. The three shapes (docs/nodes.md, carve):

- ``ball``: a ball-nose end mill, ``R - sqrt(R^2 - r^2)``;
- ``flat``: a flat end mill, ``0``;
- ``vbit``: a V-bit of included angle ``a``, ``r / tan(a / 2)``.

On a pixel grid the tool is its disc of offsets ``(dy, dx)`` with ``|(dx, dy)| s <= R`` (``s``
the pixel spacing in mm), held row by row: the half-width of each row and the profile at each
offset (:func:`disc`). The morphology (:mod:`nodes.carve.morphology`) and the exact drop-cutter
(:mod:`nodes.carve.dropcutter`) both take the tool as a :class:`Tool`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

KINDS = ("ball", "flat", "vbit")
KIND_CODES = {"ball": 0, "flat": 1, "vbit": 2}  # the kernels' tool codes
MAX_SLOPE = 1e12  # a V-bit finer than this rise per mm reaches only under its tip anyway


@dataclass(frozen=True)
class Tool:
    """A cutting tool: ``kind`` (ball, flat or vbit), ``diameter_mm`` and, for a V-bit, the
    included ``angle_deg`` (strictly between 0 and 180)."""

    kind: str
    diameter_mm: float
    angle_deg: float = 60.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown tool {self.kind!r}: one of {', '.join(KINDS)}")
        if not (math.isfinite(self.diameter_mm) and self.diameter_mm > 0):
            raise ValueError(f"a tool's diameter must be a positive number, got "
                             f"{self.diameter_mm!r}")
        if self.kind == "vbit" and not 0.0 < self.angle_deg < 180.0:
            raise ValueError(f"a V-bit's included angle must be strictly between 0 and 180 "
                             f"degrees, got {self.angle_deg!r}")

    @property
    def radius(self) -> float:
        """Radius in mm."""
        return 0.5 * self.diameter_mm

    @property
    def code(self) -> int:
        """The kind as the kernels know it (0 ball, 1 flat, 2 vbit)."""
        return KIND_CODES[self.kind]

    @property
    def slope(self) -> float:
        """A V-bit's rise per mm of radius, ``1 / tan(angle / 2)`` (0 for the other kinds),
        at most :data:`MAX_SLOPE`."""
        if self.kind != "vbit":
            return 0.0
        t = math.tan(math.radians(0.5 * self.angle_deg))
        return MAX_SLOPE if t * MAX_SLOPE <= 1.0 else 1.0 / t

    def profile(self, r) -> np.ndarray:
        """Height of the tool's surface above its tip at distance ``r`` (mm, ``r <= radius``).

        Parameters
        ----------
        r : float or array
            Distances from the axis in mm; values beyond the radius are clipped to it.

        Returns
        -------
        float64 array
            The heights in mm, the shape of ``r``.
        """
        r = np.minimum(np.abs(np.asarray(r, np.float64)), self.radius)
        if self.kind == "ball":
            rad = self.radius
            return rad - np.sqrt(np.maximum(rad * rad - r * r, 0.0))
        if self.kind == "flat":
            return np.zeros_like(r)
        return r * self.slope

    def height(self) -> float:
        """The profile at the radius: how far above its tip the tool's cutting part reaches."""
        return float(self.profile(self.radius))


def disc(tool: Tool, spacing: float):
    """The tool's disc on a grid of ``spacing`` mm, row by row.

    Returns
    -------
    half : (2 p + 1,) int64 array
        Half-width of row ``dy`` (index ``dy + p``): the offsets ``|dx| <= half[dy + p]`` lie
        on the disc, ``dx^2 + dy^2 <= (R / s)^2``.
    prof : (2 p + 1, 2 p + 1) float64 array
        ``prof[dy + p, dx + p]`` = the profile at distance ``s sqrt(dx^2 + dy^2)``; +inf off
        the disc.
    p : int
        The disc's radius in whole pixels.
    """
    rr = tool.radius / float(spacing)
    lim = rr * rr * (1.0 + 1e-12) + 1e-12  # a disc whose radius is a whole number of pixels
    p = int(math.floor(math.sqrt(lim)))
    k = np.arange(-p, p + 1)
    dy, dx = np.meshgrid(k, k, indexing="ij")
    d2 = (dx * dx + dy * dy).astype(np.float64)
    on = d2 <= lim
    prof = np.where(on, tool.profile(float(spacing) * np.sqrt(d2)), np.inf)
    half = np.abs(np.where(on, dx, 0)).max(axis=1).astype(np.int64)
    return half, prof, p


def structure(tool: Tool, spacing: float):
    """The tool's disc as the footprint and (non-flat) structuring element of a greyscale
    closing in :mod:`scipy.ndimage` terms: ``(footprint, -profile)``, 0 off the footprint."""
    _, prof, _ = disc(tool, spacing)
    on = np.isfinite(prof)
    return on, np.where(on, -prof, 0.0)
