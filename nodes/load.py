"""Loader nodes: normal maps, images, masks, label maps and height fields from files.

Decoding follows the conventions of docs/conventions.md: a normal-map PNG/TIFF
decodes as n = 2 c / c_max - 1 with R = x, G = y (OpenGL; ``convention: directx`` flips G),
B = z; EXR and NPY hold raw components. A pixel is background where the alpha is 0, where the
decoded vector's length is outside [0.5, 1.5], where it is not finite, or where a mask file
says so. Foreground normals are renormalised; background normals are (0, 0, 0).
"""

from __future__ import annotations

import pathlib

import numpy as np

from graph.errors import InputFileError
from graph.node import Bool, Choice, Float, Out, Path, Str, declare

from .imageio import check_pixels, full_scale, grey, read_npz, read_raster, to_unit


def _name(path) -> str:
    return pathlib.Path(path).name


def _probe(path, max_pixels):
    """The plan-time check of a raster file: its pixel count, from its header."""
    check_pixels(path, max_pixels)


def decode_normals(raw: np.ndarray, convention: str = "opengl") -> tuple[np.ndarray, np.ndarray]:
    """Decode a normal-map array into unit normals and the foreground mask.

    Parameters
    ----------
    raw : ndarray, H x W x 3 or H x W x 4
        Integer codes (decoded as ``2 c / c_max - 1``) or raw float components. A fourth
        channel is alpha: 0 marks background.
    convention : {"opengl", "directx"}
        ``directx`` maps have G pointing down; it is flipped to the y-up convention.

    Returns
    -------
    normals : ndarray, H x W x 3 float32
        Unit vectors on the foreground, zero on the background.
    mask : ndarray, H x W bool
    """
    if raw.ndim != 3 or raw.shape[2] not in (3, 4):
        got = 1 if raw.ndim == 2 else raw.shape[2]
        raise InputFileError(f"a normal map needs 3 channels (RGB), got {got}")
    cmax = full_scale(raw)
    vec = raw[:, :, :3].astype(np.float32)
    if cmax is not None:
        vec = vec * np.float32(2.0 / cmax) - np.float32(1.0)
    if convention == "directx":
        vec[:, :, 1] *= -1
    finite = np.isfinite(vec).all(axis=2)
    vec[~finite] = 0
    length = np.sqrt((vec.astype(np.float64) ** 2).sum(axis=2))
    mask = finite & (length >= 0.5) & (length <= 1.5)
    if raw.shape[2] == 4:
        mask &= raw[:, :, 3] != 0
    normals = np.zeros_like(vec)
    normals[mask] = (vec[mask] / length[mask, None]).astype(np.float32)
    return normals, mask


#: a map is taken for one convention when its implied gradient curls at most this fraction
#: of what it curls read the other way (the shared maps: 0.12 to 0.51; a symmetric one, 1.0)
CURL_RATIO = 0.6
CURL_CELLS = 256  # fewest 2 x 2 cells of usable normals to tell anything
CURL_ROWS = 512  # rows summed at a time, so that a huge map costs bounded memory


def green_curls(normals: np.ndarray, mask: np.ndarray) -> tuple[float, float, int]:
    """How far a normal map's implied gradient is from integrable, read each way.

    A true height field's gradient g = (p, q) = (-nx / nz, -ny / nz) has no curl:
    dq/dx - dp/dy = 0. Read with its green channel flipped, q becomes -q and the curl
    -dq/dx - dp/dy is about -2 dp/dy instead. The means of |curl| over the 2 x 2 cells whose
    four pixels are foreground with nz >= 0.3 (steeper ones are too noisy), for the map as
    given (y up: OpenGL) and with G flipped (DirectX), and the number of cells.
    """
    H = normals.shape[0]
    sums = np.zeros(2)
    cells = 0
    for r0 in range(0, max(H - 1, 0), CURL_ROWS):
        n = normals[r0:r0 + CURL_ROWS + 1]
        ok = mask[r0:r0 + CURL_ROWS + 1] & (n[..., 2] >= 0.3)
        nz = np.where(ok, n[..., 2], np.float32(1))
        p = np.where(ok, -n[..., 0] / nz, np.float32(0))
        q = np.where(ok, -n[..., 1] / nz, np.float32(0))
        cell = ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]
        dqdx = 0.5 * ((q[:-1, 1:] - q[:-1, :-1]) + (q[1:, 1:] - q[1:, :-1]))
        dpdy = -0.5 * ((p[1:, :-1] - p[:-1, :-1]) + (p[1:, 1:] - p[:-1, 1:]))  # rows go down
        sums += (np.abs(dqdx - dpdy)[cell].sum(dtype=np.float64),
                 np.abs(dqdx + dpdy)[cell].sum(dtype=np.float64))
        cells += int(cell.sum())
    if cells == 0:
        return 0.0, 0.0, 0
    return float(sums[0] / cells), float(sums[1] / cells), cells


def guess_convention(normals: np.ndarray, mask: np.ndarray) -> str | None:
    """``"opengl"`` when ``normals`` (y up) are clearly closer to a height field's normals as
    they are, ``"directx"`` when clearly closer with y flipped (:func:`green_curls`: one curl
    below :data:`CURL_RATIO` of the other), else ``None`` (a map symmetric top to bottom, a
    flat or tiny one, tells nothing)."""
    opengl, directx, cells = green_curls(normals, mask)
    if cells < CURL_CELLS:
        return None
    if opengl < CURL_RATIO * directx:
        return "opengl"
    if directx < CURL_RATIO * opengl:
        return "directx"
    return None


def threshold_mask(raw: np.ndarray, threshold: float = 0.5, invert: bool = False) -> np.ndarray:
    """Foreground where the grey level (0..1) exceeds ``threshold``; alpha 0 is background.
    A boolean array (a mask saved as ``.npy``) is taken as it is: true = 1."""
    unit = raw.astype(np.float32) if raw.dtype == bool else to_unit(raw)
    mask = grey(unit) > threshold
    if raw.ndim == 3 and raw.shape[2] in (2, 4):
        mask &= raw[:, :, -1] != 0
    return ~mask if invert else mask


def _read_mask(path, shape, max_pixels, threshold=0.5, invert=False):
    mask = threshold_mask(read_raster(path, max_pixels), threshold, invert)
    if mask.shape != tuple(shape):
        raise InputFileError(f"{_name(path)}: mask is {mask.shape[1]}x{mask.shape[0]} but the "
                             f"map is {shape[1]}x{shape[0]}", field="mask")
    return mask


@declare("load_normals", version="1",
         outputs=[Out("normals", "normals"), Out("mask", "mask")],
         params=[Path("path", "normal map: PNG/TIFF (8 or 16 bit), EXR or NPY", required=True,
                      probe=_probe),
                 Path("mask", "optional mask image: white = object", probe=_probe),
                 Choice("convention", "opengl", ["opengl", "directx", "auto"],
                        "directx maps have G pointing down; they are flipped. auto: the "
                        "reading whose implied gradient curls clearly less (else opengl); "
                        "either named one is warned about when the map looks like the other")])
def load_normals(path, mask, convention, ctx):
    """Read a normal map; background where alpha is 0, the vector length is outside
    [0.5, 1.5], or the mask file is black. The green channel's direction is checked
    (:func:`guess_convention`): ``auto`` follows it, a named convention it contradicts is
    warned about."""
    max_pixels = ctx.max_pixels
    try:
        normals, fg = decode_normals(read_raster(path, max_pixels),
                                     "opengl" if convention == "auto" else convention)
    except InputFileError as exc:
        if exc.field is None and not exc.message.startswith(_name(path)):
            exc.message = f"{_name(path)}: {exc.message}"
        raise exc.located(field="path")
    if mask is not None:
        try:
            fg &= _read_mask(mask, fg.shape, max_pixels)
        except InputFileError as exc:
            raise exc.located(field="mask")
        normals[~fg] = 0
    if not fg.any():
        ctx.warn(f"{_name(path)}: no foreground pixel")
        return {"normals": normals, "mask": fg}
    if guess_convention(normals, fg) == "directx":  # G reads better the other way
        if convention == "auto":  # as decoding with G flipped gives it (background stays +0)
            normals[:, :, 1] = np.where(fg, -normals[:, :, 1], np.float32(0))
        else:
            other = "directx" if convention == "opengl" else "opengl"
            ctx.warn(f"{_name(path)}: the map looks like the {other} convention (green "
                     f"{'down' if other == 'directx' else 'up'}), not {convention}: read as "
                     f"{convention}, its implied gradient is far from a height field's; set "
                     f"convention: {other} or auto")
    return {"normals": normals, "mask": fg}


@declare("load_image", version="1",
         outputs=[Out("image", "image")],
         params=[Path("path", "PNG/JPG/TIFF/EXR/NPY image", required=True,
                      probe=_probe),
                 Bool("gray", False, "convert to one grey channel (Rec. 601 luma)")])
def load_image(path, gray, ctx):
    """Read an image as float32 in [0, 1] (integer codes scaled by their full scale);
    always H x W x 3, or H x W with ``gray``. Alpha is dropped."""
    try:
        raw = read_raster(path, ctx.max_pixels)
    except InputFileError as exc:
        raise exc.located(field="path")
    if raw.ndim == 3 and raw.shape[2] not in (1, 2, 3, 4):
        raise InputFileError(f"{_name(path)}: an image has 1 to 4 channels, got "
                             f"{raw.shape[2]}", field="path")
    if raw.ndim not in (2, 3):
        raise InputFileError(f"{_name(path)}: expected a 2-D image, got shape {raw.shape}",
                             field="path")
    unit = to_unit(raw)
    if not np.isfinite(unit).all():
        raise InputFileError(f"{_name(path)}: the image holds non-finite values", field="path")
    if gray:
        return np.ascontiguousarray(grey(unit), dtype=np.float32)
    if unit.ndim == 2:
        return np.repeat(unit[:, :, None], 3, axis=2)
    if unit.shape[2] in (1, 2):
        return np.repeat(unit[:, :, :1], 3, axis=2)
    return np.ascontiguousarray(unit[:, :, :3])


@declare("load_mask", version="1",
         outputs=[Out("mask", "mask")],
         params=[Path("path", "mask image (white = object) or NPY", required=True,
                      probe=_probe),
                 Float("threshold", 0.5, "grey level (0..1) above which a pixel is object",
                       ge=0.0, le=1.0),
                 Bool("invert", False, "swap object and background")])
def load_mask(path, threshold, invert, ctx):
    """Read a mask: object where the grey level exceeds ``threshold`` (alpha 0 = background)."""
    try:
        raw = read_raster(path, ctx.max_pixels)
    except InputFileError as exc:
        raise exc.located(field="path")
    return threshold_mask(raw, threshold, invert)


def relabel(values: np.ndarray) -> np.ndarray:
    """Distinct values (or colours, for H x W x C) -> labels 0..K-1 in ascending order."""
    if values.ndim == 3:
        flat = values.reshape(-1, values.shape[2])
        _, inverse = np.unique(flat, axis=0, return_inverse=True)
    else:
        _, inverse = np.unique(values.reshape(-1), return_inverse=True)
    return inverse.reshape(values.shape[:2]).astype(np.int32)


@declare("load_labels", version="1",
         outputs=[Out("labels", "labels")],
         params=[Path("path", "label image (PNG grey or colour, 8/16 bit) or NPY", required=True,
                      probe=_probe)])
def load_labels(path, ctx):
    """Read a label map: its distinct values become labels 0..K-1 in ascending order."""
    try:
        raw = read_raster(path, ctx.max_pixels)
    except InputFileError as exc:
        raise exc.located(field="path")
    if raw.ndim == 3 and raw.shape[2] == 4:
        raw = raw[:, :, :3]
    if raw.dtype.kind == "f" and not (np.isfinite(raw).all() and (raw == np.round(raw)).all()):
        raise InputFileError(f"{_name(path)}: a label map holds whole numbers; this one holds "
                             "fractions or non-finite values", field="path")
    return relabel(raw)


@declare("load_height", version="1",
         outputs=[Out("height", "height"), Out("mask", "mask")],
         params=[Path("path", "height map: EXR, NPY, NPZ, TIFF or 16-bit PNG", required=True,
                      probe=_probe),
                 Float("scale", 1.0, "multiplies every height (to pixel units)", ge=-1e6,
                       le=1e6),
                 Str("key", None, "array name inside an NPZ file", nullable=True),
                 Float("nodata", None, "a value that marks background (e.g. 0 for unknown "
                       "disparity)", nullable=True, ge=-3e38, le=3e38)])
def load_height(path, scale, key, nodata, ctx):
    """Read a height field; NaN, non-finite (and ``nodata``) pixels become background with
    height 0."""
    try:
        if pathlib.Path(path).suffix.lower() == ".npz":
            check_pixels(path, ctx.max_pixels)
            raw = read_npz(path, key)
        else:
            raw = read_raster(path, ctx.max_pixels)
    except InputFileError as exc:
        raise exc.located(field="key" if "'key'" in exc.message else "path")
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if raw.ndim != 2:
        ch = raw.shape[2] if raw.ndim == 3 else raw.ndim
        raise InputFileError(f"{_name(path)}: a height map has one channel, got "
                             f"{ch if raw.ndim == 3 else f'{raw.ndim} dimensions'}",
                             field="path")
    if raw.dtype == np.uint8:
        ctx.warn(f"{_name(path)}: an 8-bit height map has only 256 levels (terraces); "
                 "prefer 16-bit PNG, TIFF or EXR")
    z = raw.astype(np.float64)
    del raw
    mask = np.isfinite(z)
    if nodata is not None:
        mask &= z != nodata
    if not mask.any():
        ctx.warn(f"{_name(path)}: no valid height value")
    with np.errstate(over="ignore"):  # heights beyond float32's range: refused just below
        z *= scale  # in place, and the background set to 0: no whole-map temporaries
        np.copyto(z, 0.0, where=~mask)
        height = z.astype(np.float32)
    if not np.isfinite(height).all():
        raise InputFileError(f"{_name(path)}: heights overflow after scaling", field="scale")
    return {"height": height, "mask": mask}

