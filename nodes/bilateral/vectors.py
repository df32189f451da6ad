"""The bilateral filter's vectors in and out: lengths, the foreground, unit normals, normalising.

A vector is foreground where it is finite and longer than ``normal_algebra.FG_EPS`` (the rule of
the normal operators). The filter works on the unit normals channel-first (3 x H x W float32,
zero on the background) and normalises its sums back to (H, W, 3) unit vectors. These
elementwise steps run on two halves of the rows at once (``schedule.by_rows``): a row's floats
do not depend on it.
"""

from __future__ import annotations

import functools

import numpy as np

from ..normal_algebra import FG_EPS
from .schedule import by_rows


def is_foreground(length, out=None):
    """The foreground rule of the operators (``normal_algebra.FG_EPS``) on vector lengths:
    longer than FG_EPS and finite (non-finite vectors are background)."""
    return np.logical_and(np.isfinite(length), length > FG_EPS, out=out)


def lengths(n, length, fg, r0, r1) -> None:
    """Rows [r0, r1) of the lengths of the vectors ``n`` (H x W x 3 float32), (x^2 + y^2) + z^2
    then the root, into ``length``, and :func:`is_foreground` of them into ``fg``."""
    part = length[r0:r1]
    np.multiply(n[r0:r1, :, 0], n[r0:r1, :, 0], out=part)
    part += n[r0:r1, :, 1] * n[r0:r1, :, 1]
    part += n[r0:r1, :, 2] * n[r0:r1, :, 2]
    np.sqrt(part, out=part)
    is_foreground(part, out=fg[r0:r1])


def foreground(normals: np.ndarray):
    """(unit normals channel-first, 3 x H x W float32, zero on the background; foreground mask),
    as ``filtering.bilateral_filter`` makes them, of the vectors ``normals`` (H x W x 3)."""
    n = np.asarray(normals, dtype=np.float32)
    length = np.empty(n.shape[:2], np.float32)
    fg = np.empty(n.shape[:2], bool)
    by_rows(n.shape[0], functools.partial(lengths, n, length, fg))
    unit = np.zeros((3,) + n.shape[:2], np.float32)
    for j in range(3):
        np.divide(n[..., j], length, out=unit[j], where=fg)
    return unit, fg


def normalise_result(acc, unit, fg, res=None):
    """(H, W, 3) float32 unit vectors of the channel-first sums ``acc`` (3 x H*W), written into
    ``res`` (zero) if given; where the weights cancelled exactly (cannot happen for real data)
    the input is kept."""
    h, w = fg.shape
    if res is None:
        res = np.zeros((h, w, 3), np.float32)
    good = np.empty((h, w), bool)

    def rows(r0, r1):
        part = acc[:, r0 * w:r1 * w]
        length = np.einsum("jn,jn->n", part, part).reshape(r1 - r0, w)
        np.sqrt(length, out=length)
        np.logical_and(fg[r0:r1], (length > 1e-12) & np.isfinite(length), out=good[r0:r1])
        for j in range(3):
            np.divide(part[j].reshape(r1 - r0, w), length, out=res[r0:r1, :, j],
                      where=good[r0:r1])

    by_rows(h, rows)
    bad = fg & ~good
    if bad.any():
        res[bad] = unit[:, bad].T
    return res
