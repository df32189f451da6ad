"""Gaussian blurs whose cost is bounded by the picture, not by the sigma asked for.

A kernel wider than the picture adds nothing a kernel as wide as the picture does not (every
tap beyond the far edge reads the border again), yet a sigma of 10^8 px would otherwise build
a kernel of 10^9 taps. These helpers keep the libraries' own kernels for every sigma whose
kernel fits the picture (same results as calling them directly), and clip the kernel's radius
to the picture's longer side beyond that.
"""

from __future__ import annotations

import math

import numpy as np


def clipped_radius(sigma: float, shape, truncate: float = 4.0) -> int:
    """scipy's kernel radius ``int(truncate * sigma + 0.5)``, at most the longer side of the
    picture (``shape[:2]``)."""
    return max(1, min(int(truncate * float(sigma) + 0.5), max(int(shape[0]), int(shape[1]), 1)))


def gaussian(a: np.ndarray, sigma: float, mode: str = "nearest") -> np.ndarray:
    """``scipy.ndimage.gaussian_filter`` over the first two axes of ``a`` (channels of an
    (H, W, C) array are blurred separately), with the kernel clipped to the picture."""
    from scipy import ndimage  # deferred: start-up of the command line

    a = np.asarray(a)
    sigmas = (float(sigma), float(sigma)) + (0.0,) * (a.ndim - 2)
    return ndimage.gaussian_filter(a, sigmas, mode=mode, radius=clipped_radius(sigma, a.shape))


def cv_gaussian(a: np.ndarray, sigma: float, border: int) -> np.ndarray:
    """``cv2.GaussianBlur(a, (0, 0), sigma)`` with OpenCV's own kernel size (3 sigma a side for
    8-bit pictures, 4 sigma otherwise), clipped to twice the picture's longer side plus one; a
    copy of ``a`` for a kernel under 3 taps or a sigma that is not finite."""
    import cv2

    a = np.asarray(a)
    if not math.isfinite(sigma):  # no kernel size to round to
        return a.copy()
    reach = 3.0 if a.dtype == np.uint8 else 4.0
    k = int(round(float(sigma) * reach * 2 + 1)) | 1
    k = min(k, 2 * max(a.shape[0], a.shape[1]) + 1)
    if k < 3:
        return a.copy()
    return cv2.GaussianBlur(a, (k, k), sigmaX=float(sigma), sigmaY=float(sigma),
                            borderType=border)
