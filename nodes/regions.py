"""Connected regions of a mask.

:func:`label4` numbers the 4-connected regions of a mask 1..K in the raster order of their first
pixel, as ``scipy.ndimage.label`` does with its default structure. It is OpenCV's labelling:
the same numbers, and in a new process importing OpenCV costs a tenth of what importing
``scipy.ndimage`` does, which a late change (a solve and a mesh cut along the mask) would pay.
"""

from __future__ import annotations

import numpy as np


def label4(mask) -> tuple[np.ndarray, int]:
    """The 4-connected regions of ``mask`` (2-D, true = inside).

    Returns
    -------
    labels : (H, W) int32
        0 outside, 1..K inside, numbered in the raster order of each region's first pixel
    count : int
        K, the number of regions
    """
    import cv2

    m = np.ascontiguousarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"label4 takes a 2-D mask, not {m.ndim}-D")
    if m.size == 0:
        return np.zeros(m.shape, np.int32), 0
    n, labels = cv2.connectedComponents(m.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    return labels, int(n) - 1
