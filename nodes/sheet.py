"""A contact sheet: one labelled picture with a thumbnail of every map of a run.

``contact_sheet(items)`` lays the thumbnails out in a grid, each with its label written under it,
so that a user sees every intermediate layer at a glance. How each port type is drawn:

- normals: RGB = (n + 1) / 2, background (zero vectors) black;
- height: Lambert shading (light from the top-left) mixed with the normalised height;
- gradient: drawn as the normals it stands for, normalize(-gx, -gy, 1), as RGB;
- mask: white foreground on black; labels: one distinct colour per label;
- image: as it is (grey repeated to RGB), clipped to [0, 1];
- mesh: a small top view: the highest upward-facing surface, shaded.
"""

from __future__ import annotations

import math

import numpy as np

from graph.types import bounds

from .shade import lambert_shade

_BG = 24  # cell background grey (8 bit)


def _normalise(a: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    a = np.nan_to_num(np.asarray(a, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    sel = a if valid is None else a[valid]
    if sel.size == 0:
        return np.zeros_like(a)
    lo, hi = float(sel.min()), float(sel.max())
    return (a - lo) / (hi - lo) if hi > lo else np.zeros_like(a)


def _rgb(a: np.ndarray) -> np.ndarray:
    a = np.clip(np.nan_to_num(np.asarray(a, dtype=np.float64)), 0.0, 1.0)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    return (a[:, :, :3] * 255.0 + 0.5).astype(np.uint8)


def _shaded_height(z: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    z = np.nan_to_num(np.asarray(z, dtype=np.float64))
    out = 0.6 * lambert_shade(z) + 0.4 * _normalise(z, valid)
    if valid is not None:
        out = np.where(valid, out, 0.0)
    return out


def _label_colours(labels: np.ndarray) -> np.ndarray:
    import cv2

    lab = np.asarray(labels, dtype=np.int64)
    k = np.arange(int(lab.max()) + 1 if lab.size else 1)
    hue = (k * 0.6180339887) % 1.0  # golden-ratio hues: neighbours differ
    hsv = np.stack([hue * 180.0, np.full_like(hue, 200.0), np.full_like(hue, 230.0)], 1)
    palette = cv2.cvtColor(hsv.astype(np.uint8)[None], cv2.COLOR_HSV2RGB)[0]
    palette[0] = (40, 40, 40) if len(palette) > 1 else palette[0]
    return palette[np.clip(lab, 0, len(palette) - 1)]


def _mesh_top_view(mesh, size: int) -> np.ndarray | None:
    from .mesh.raster import raster_top

    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(v) == 0 or len(f) == 0:
        return None
    lo, hi = bounds(v)
    ext = hi[:2] - lo[:2]
    if not np.all(np.isfinite(ext)) or ext.max() <= 0:
        return None
    spacing = ext.max() / size
    w = max(1, int(math.ceil(ext[0] / spacing)))
    h = max(1, int(math.ceil(ext[1] / spacing)))
    out = np.full((h, w), -np.inf)
    raster_top(v, f, lo[0] + 0.5 * spacing, hi[1] - 0.5 * spacing, spacing, h, w, out)
    valid = np.isfinite(out)
    z = np.where(valid, out, lo[2]) / spacing  # pixel units for the shading
    return _rgb(_shaded_height(z, valid))


def thumbnail_rgb(port_type: str, value) -> np.ndarray | None:
    """Full-size RGB uint8 picture of one value (None where the type cannot be drawn)."""
    if port_type == "mesh":
        return _mesh_top_view(value, 256)
    a = np.asarray(value)
    if port_type == "normals":
        a = np.nan_to_num(a.astype(np.float64))
        bg = ~np.any(a != 0, axis=2)
        rgb = (a + 1.0) / 2.0
        rgb[bg] = 0.0
        return _rgb(rgb)
    if port_type == "height":
        return _rgb(_shaded_height(a))
    if port_type == "gradient":
        g = np.nan_to_num(a.astype(np.float64))
        n = np.dstack([-g[..., 0], -g[..., 1], np.ones(g.shape[:2])])
        n /= np.linalg.norm(n, axis=2, keepdims=True)
        return _rgb((n + 1.0) / 2.0)
    if port_type == "mask":
        return _rgb(a.astype(np.float64))
    if port_type == "labels":
        return _label_colours(a)
    if port_type == "image":
        return _rgb(a)
    return None


def _fit(rgb: np.ndarray, thumb: int) -> np.ndarray:
    import cv2

    h, w = rgb.shape[:2]
    scale = thumb / max(h, w)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_NEAREST
    small = cv2.resize(rgb, (nw, nh), interpolation=interp)
    cell = np.full((thumb, thumb, 3), _BG, dtype=np.uint8)
    y0, x0 = (thumb - nh) // 2, (thumb - nw) // 2
    cell[y0:y0 + nh, x0:x0 + nw] = small
    return cell


def _text(img: np.ndarray, text: str, x: int, y: int, width: int, scale: float, colour):
    import cv2

    font = cv2.FONT_HERSHEY_SIMPLEX
    text = text.encode("ascii", "replace").decode()
    while text and cv2.getTextSize(text, font, scale, 1)[0][0] > width:
        text = text[:-2] + "~" if len(text) > 2 else ""
    cv2.putText(img, text, (x, y), font, scale, colour, 1, cv2.LINE_AA)


def contact_sheet(items, columns: int | None = None, thumb: int = 256) -> np.ndarray:
    """One picture holding a labelled thumbnail of each item.

    Parameters
    ----------
    items : list of (label, port_type_name, value) or (label, port_type_name, value, note)
        The maps of a run, e.g. ``("split.detail", "normals", array)``. Items whose type cannot be
        drawn are skipped; meshes appear as a small shaded top view. The second line under a
        thumbnail is ``note`` when given, else the type's name.
    columns : int, optional
        Thumbnails per row (default: about the square root of their number).
    thumb : int
        Side of a thumbnail in pixels.

    Returns
    -------
    (H, W, 3) uint8 array
        RGB picture (black background, grey cells, white labels).
    """
    import cv2

    thumb = max(16, int(thumb))
    cells = []
    for label, ptype, value, *note in items:
        try:
            rgb = thumbnail_rgb(str(ptype), value)
        except (ValueError, TypeError, IndexError):
            rgb = None
        if rgb is None:
            continue
        cells.append((str(label), str(note[0] if note else ptype), _fit(rgb, thumb)))
    scale = max(0.35, 0.45 * thumb / 256)  # legible on small thumbnails too
    (_, th), base = cv2.getTextSize("Ag", cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    band = int(math.ceil(2.2 * (th + base) + 4))
    if not cells:
        img = np.zeros((thumb + band, thumb, 3), dtype=np.uint8)
        _text(img, "nothing to show", 4, thumb // 2, thumb - 8, scale, (200, 200, 200))
        return img
    n = len(cells)
    cols = int(columns) if columns else int(math.ceil(math.sqrt(n)))
    cols = max(1, min(cols, n))
    rows = int(math.ceil(n / cols))
    gap = max(2, thumb // 32)
    ch, cw = thumb + band, thumb
    img = np.zeros((rows * ch + (rows + 1) * gap, cols * cw + (cols + 1) * gap, 3), np.uint8)
    for k, (label, ptype, cell) in enumerate(cells):
        r, c = divmod(k, cols)
        y, x = gap + r * (ch + gap), gap + c * (cw + gap)
        img[y:y + thumb, x:x + thumb] = cell
        _text(img, label, x + 2, y + thumb + 2 + th, cw - 4, scale, (255, 255, 255))
        _text(img, ptype, x + 2, y + thumb + 4 + 2 * th + base, cw - 4, scale * 0.8,
              (160, 160, 160))
    return img


def contact_table(cells, row_labels=None, col_labels=None, thumb: int = 256,
                  title: str | None = None) -> np.ndarray:
    """A table of thumbnails: ``cells[r][c]`` is ``(label, port_type, value)`` or None (an
    empty cell), or ``(label, None, None)`` for a cell that only says ``label`` (a failed
    case). Row labels are written at the left, column labels above; each cell's label under
    its picture.

    Returns
    -------
    (H, W, 3) uint8 array
    """
    import cv2

    thumb = max(16, int(thumb))
    rows = len(cells)
    cols = max((len(r) for r in cells), default=0)
    scale = max(0.35, 0.45 * thumb / 256)
    font = cv2.FONT_HERSHEY_SIMPLEX
    (_, th), base = cv2.getTextSize("Ag", font, scale, 1)
    band = int(math.ceil(1.4 * (th + base) + 4))
    gap = max(2, thumb // 32)
    left = 0
    if row_labels:
        left = min(2 * thumb, max(cv2.getTextSize(str(t), font, scale, 1)[0][0]
                                  for t in row_labels) + 2 * gap)
    top = band if col_labels else 0
    head = band if title else 0
    ch, cw = thumb + band, thumb
    h = head + top + rows * ch + (rows + 1) * gap
    w = left + cols * cw + (cols + 1) * gap
    img = np.zeros((max(h, 1), max(w, 1), 3), np.uint8)
    if title:
        _text(img, title, gap, th + gap, w - 2 * gap, scale, (255, 255, 255))
    for c, label in enumerate(col_labels or []):
        x = left + gap + c * (cw + gap)
        _text(img, str(label), x + 2, head + th + 2, cw - 4, scale, (255, 220, 120))
    for r in range(rows):
        y = head + top + gap + r * (ch + gap)
        if row_labels:
            _text(img, str(row_labels[r]), gap, y + thumb // 2, left - gap, scale,
                  (255, 220, 120))
        for c, item in enumerate(cells[r]):
            if item is None:
                continue
            label, ptype, value = item
            x = left + gap + c * (cw + gap)
            rgb = None
            if ptype is not None:
                try:
                    rgb = thumbnail_rgb(str(ptype), value)
                except (ValueError, TypeError, IndexError):
                    rgb = None
            cell = (_fit(rgb, thumb) if rgb is not None
                    else np.full((thumb, thumb, 3), _BG, dtype=np.uint8))
            img[y:y + thumb, x:x + thumb] = cell
            if rgb is None:
                _text(img, "failed" if ptype is None else "not drawable", x + 4, y + thumb // 2,
                      cw - 8, scale, (255, 120, 120))
            _text(img, str(label), x + 2, y + thumb + 2 + th, cw - 4, scale, (255, 255, 255))
    return img
