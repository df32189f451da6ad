"""A toolpath seen from above: its moves drawn over the shaded relief, at the relief's pixels.

The relief (mm above the bed) is Lambert-shaded as the ``shade`` node shades a height field
(:func:`nodes.shade.lambert_shade`, light from the top left), its heights taken in pixels so
that slopes look as they are. Each program's moves are drawn as anti-aliased lines one pixel
wide, blended over it at :data:`ALPHA`: the moves that cut (``G1`` that change X or Y) in the
program's colour (:data:`COLOURS`: finishing orange, roughing blue), the rapids (``G0``) in
:data:`RAPID_COLOUR`; a plunge (``G1`` straight down) is a dot. A point at ``(x, y)`` mm lies at
column ``x / s - 0.5``, row ``H - y / s - 0.5`` (``s`` mm a pixel), the pixel centres'
convention of :mod:`nodes.carve.dropcutter`. Where the lines are closer than a pixel the
raster shows as a tint; the drawing is deterministic (OpenCV's fixed-point lines).
"""

from __future__ import annotations

import numpy as np

from .toolpath import PLUNGE, RAPID

COLOURS = {"finishing": (1.0, 0.45, 0.05), "roughing": (0.15, 0.45, 1.0)}
RAPID_COLOUR = (0.1, 0.85, 0.35)
ALPHA = 0.6
SHIFT = 4  # fractional bits of the drawn points (1/16 pixel)
BAND = 512  # rows shaded and blended at a time


def _pixels(points: np.ndarray, height: int, spacing: float) -> np.ndarray:
    """The points' (x, y) mm as fixed-point pixel coordinates (column, row) for OpenCV."""
    col = points[:, 0] / spacing - 0.5
    row = height - points[:, 1] / spacing - 0.5
    return np.rint(np.stack([col, row], 1) * (1 << SHIFT)).astype(np.int32)


def _bytes(colour):
    return tuple(int(round(255 * c)) for c in colour)


def path_picture(target: np.ndarray, spacing: float, paths) -> np.ndarray:
    """The paths over the shaded relief.

    Parameters
    ----------
    target : (H, W) array
        The relief in mm.
    spacing : float
        One pixel in mm.
    paths : list of Toolpath
        Drawn in order (roughing under finishing when both are given).

    Returns
    -------
    (H, W, 3) float32 array in [0, 1]
    """
    import cv2

    from ..shade import lambert_shade

    t = np.asarray(target, np.float64)
    h, w = t.shape
    layers = []  # per drawn program: its lines' colours and their coverage, 4 bytes a pixel
    for path in paths:
        pts = np.asarray(path.points, np.float64)
        if len(pts) < 2:
            continue
        layer = np.zeros((h, w, 3), np.uint8)  # OpenCV blends its smooth lines on 8 bits
        cover = np.zeros((h, w), np.uint8)
        px = _pixels(pts, h, spacing)
        moved = np.any(px[1:] != px[:-1], axis=1)
        kind = path.moves[1:]
        own = COLOURS.get(path.name, COLOURS["finishing"])
        for sel, colour in ((moved & (kind == RAPID), RAPID_COLOUR),
                            (moved & (kind != RAPID), own)):
            idx = np.nonzero(sel)[0]
            if idx.size:
                lines = list(np.stack([px[idx], px[idx + 1]], 1).reshape(-1, 2, 1, 2))
                cv2.polylines(layer, lines, False, _bytes(colour), 1, cv2.LINE_AA, SHIFT)
                cv2.polylines(cover, lines, False, 255, 1, cv2.LINE_AA, SHIFT)
        for c, r in px[np.nonzero((kind == PLUNGE) & ~moved)[0] + 1]:
            cv2.circle(layer, (int(c), int(r)), 2 << SHIFT, _bytes(RAPID_COLOUR), -1,
                       cv2.LINE_AA, SHIFT)
            cv2.circle(cover, (int(c), int(r)), 2 << SHIFT, 255, -1, cv2.LINE_AA, SHIFT)
        layers.append((layer, cover))
    picture = np.empty((h, w, 3), np.float32)
    for r0 in range(0, h, BAND):  # shaded and blended by bands of rows (one row of margin
        r1 = min(r0 + BAND, h)    # for the shading's slopes)
        a0, a1 = max(r0 - 1, 0), min(r1 + 1, h)
        grey = lambert_shade(t[a0:a1] / float(spacing))[r0 - a0:r0 - a0 + r1 - r0]
        out = np.repeat((0.15 + 0.85 * grey)[:, :, None], 3, axis=2).astype(np.float32)
        for layer, cover in layers:
            lay, cov = layer[r0:r1], cover[r0:r1]
            a = cov.astype(np.float32) / 255.0
            colour = lay.astype(np.float32) / np.maximum(cov, 1).astype(np.float32)[:, :, None]
            a = (ALPHA * a)[:, :, None]
            out = out * (1.0 - a) + np.clip(colour, 0.0, 1.0) * a
        picture[r0:r1] = np.clip(out, 0.0, 1.0)
    return picture
