"""Map and image files: reading and writing PNG, JPEG, TIFF (OpenCV), EXR (OpenEXR), NPY/NPZ.

Readers check the pixel count from the file's header before decoding anything and report
every problem (missing, truncated, corrupt, wrong shape) as
:class:`graph.errors.InputFileError`; the ``load_*`` nodes (:mod:`nodes.load`) decode what they
read into the value types. Writers embed text metadata where the format allows (PNG tEXt
chunks, EXR header attributes) and write deterministic bytes.

The map types' writers, registered with :func:`graph.registry.writer` (the engine picks one by
an output's type and extension; the encodings are those of docs/conventions.md):

| type | extensions |
|---|---|
| normals | .png (16-bit RGB, background black), .exr (float R, G, B), .npy |
| height | .exr (float, one channel Y), .npy, .png (16-bit grey: min -> 0, max -> 65535), .tif |
| gradient | .exr (float channels X, Y), .npy |
| mask, labels | .png (mask 0/255; labels as their value, 8 or 16 bit), .npy |
| image | .png (8-bit), .jpg, .exr, .npy |
"""

from __future__ import annotations

import json
import os
import pathlib
import struct
import zipfile
import zlib

import numpy as np

from graph.errors import InputFileError
from graph.registry import writer

os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")  # read when cv2 is first imported

RASTER_EXTS = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp"}


def _fail(path, message) -> InputFileError:
    return InputFileError(f"{pathlib.Path(path).name}: {message}")


# -- probing -----------------------------------------------------------------------------------

def probe_shape(path) -> tuple[int, int]:
    """(height, width) read from the file's header without decoding its pixels."""
    path = pathlib.Path(path)
    ext = path.suffix.lower()
    if not os.path.lexists(path):  # said so for every format (OpenEXR's own words name the
        raise _fail(path, "file not found")  # whole path)
    try:
        if ext == ".npy":
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
            return _hw(path, arr.shape)
        if ext == ".npz":
            with zipfile.ZipFile(path) as zf:
                best = (0, 0)
                for name in zf.namelist():
                    with zf.open(name) as fh:
                        version = np.lib.format.read_magic(fh)
                        hdr = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)(fh)
                    shape = hdr[0]
                    if len(shape) >= 2 and shape[0] * shape[1] > best[0] * best[1]:
                        best = (shape[0], shape[1])
                return best
        if ext == ".exr":
            import OpenEXR

            with OpenEXR.File(str(path), header_only=True) as f:
                lo, hi = f.header()["dataWindow"]
                return int(hi[1] - lo[1] + 1), int(hi[0] - lo[0] + 1)
        from PIL import Image

        Image.MAX_IMAGE_PIXELS = None  # we apply our own limit
        with Image.open(path) as im:
            w, h = im.size
            return h, w
    except InputFileError:
        raise
    except FileNotFoundError:
        raise _fail(path, "file not found") from None
    except Exception as exc:  # noqa: BLE001 - any header failure means a bad file
        raise _fail(path, f"not a readable {ext or 'image'} file ({_short(exc)})") from None


def _hw(path, shape):
    if len(shape) < 2:
        raise _fail(path, f"expected a 2-D map, got an array of shape {tuple(shape)}")
    if shape[0] == 0 or shape[1] == 0:
        raise _fail(path, f"the array is empty (shape {tuple(shape)})")
    return int(shape[0]), int(shape[1])


def _short(exc) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:160] if text else type(exc).__name__


#: OpenCV's own ceiling on a decoded image (CV_IO_MAX_IMAGE_PIXELS): beyond it imdecode fails
#: an assertion, so such a file is refused by name first
OPENCV_MAX_PIXELS = 1 << 30


def check_pixels(path, max_pixels: int) -> tuple[int, int]:
    h, w = probe_shape(path)
    if h * w > max_pixels:
        raise _fail(path, f"{w} x {h} = {w * h} pixels exceeds the limit of {max_pixels} "
                    "(raise it with --max-pixels)")
    return h, w


# -- reading -----------------------------------------------------------------------------------

def _looks_truncated(path: pathlib.Path, ext: str) -> bool:
    size = path.stat().st_size
    with open(path, "rb") as fh:
        if ext == ".png":
            fh.seek(max(0, size - 12))
            return not fh.read().endswith(b"IEND\xaeB`\x82")
        if ext in (".jpg", ".jpeg"):
            fh.seek(max(0, size - 2))
            return fh.read() != b"\xff\xd9"
    return False


def read_raster(path, max_pixels: int) -> np.ndarray:
    """Decode an image file to an array of its native dtype, channels in RGB(A) order.

    PNG/JPEG/TIFF through OpenCV, EXR through OpenEXR, NPY directly. Grey files give H x W.
    """
    import cv2

    path = pathlib.Path(path)
    ext = path.suffix.lower()
    check_pixels(path, max_pixels)
    if ext == ".npy":
        return read_npy(path)
    if ext == ".exr":
        return read_exr(path)
    if ext == ".npz":
        raise _fail(path, "an NPZ archive holds several arrays; use load_height with 'key'")
    if ext not in RASTER_EXTS:
        raise _fail(path, f"unsupported file type '{ext}'")
    if _looks_truncated(path, ext):
        raise _fail(path, "the file is truncated")
    h, w = probe_shape(path)
    if h * w > OPENCV_MAX_PIXELS:
        raise _fail(path, f"{w} x {h} = {w * h} pixels is more than the image decoder accepts "
                    f"({OPENCV_MAX_PIXELS}, whatever --max-pixels says)")
    data = np.fromfile(str(path), dtype=np.uint8)
    try:
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise _fail(path, f"not a readable {ext} image ({_short(exc)})") from None
    if img is None or img.size == 0:
        raise _fail(path, f"not a readable {ext} image (corrupt file?)")
    if img.ndim == 3:
        if img.shape[2] == 3:
            img = img[:, :, ::-1]
        elif img.shape[2] == 4:
            img = img[:, :, [2, 1, 0, 3]]
    return np.ascontiguousarray(img)


def read_npy(path) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:
        raise _fail(path, f"not a plain numeric array ({_short(exc)})") from None
    except Exception as exc:  # noqa: BLE001
        raise _fail(path, f"not a readable NPY file ({_short(exc)})") from None
    return _numeric(path, arr)


def _numeric(path, arr):
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biuf":
        raise _fail(path, f"expected a numeric array, got dtype {getattr(arr, 'dtype', '?')}")
    if arr.ndim >= 2 and 0 in arr.shape[:2]:
        raise _fail(path, f"the array is empty (shape {arr.shape})")
    return arr


def read_npz(path, key: str | None) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as z:
            names = list(z.files)
            if key is None:
                maps = [n for n in names if z[n].ndim >= 2]
                if len(maps) != 1:
                    raise _fail(path, f"holds arrays {', '.join(names)}; set 'key' to choose one")
                key = maps[0]
            if key not in names:
                raise _fail(path, f"has no array '{key}'; it holds {', '.join(names)}")
            return _numeric(path, z[key])
    except InputFileError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise _fail(path, f"not a readable NPZ file ({_short(exc)})") from None


_EXR_ORDER = ("R", "G", "B", "A", "X", "Y", "Z")


def read_exr(path) -> np.ndarray:
    """Float32 pixels: H x W for one channel, else H x W x C in R, G, B, A order (other
    channel names after those, sorted)."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            chans = {k: np.asarray(v.pixels, dtype=np.float32) for k, v in f.channels().items()}
    except Exception as exc:  # noqa: BLE001
        raise _fail(path, f"not a readable EXR file ({_short(exc)})") from None
    if not chans:
        raise _fail(path, "the EXR file has no channels")
    names = sorted(chans, key=lambda n: (_EXR_ORDER.index(n) if n in _EXR_ORDER else 99, n))
    if len(names) == 1:
        return chans[names[0]]
    if set(names) >= {"R", "G", "B"}:
        names = [n for n in ("R", "G", "B", "A") if n in chans]
    return np.stack([chans[n] for n in names], axis=-1)


def full_scale(arr: np.ndarray) -> float | None:
    """The maximum code of an integer image (255, 65535), None for float data."""
    if arr.dtype.kind in "ui":
        return float(np.iinfo(arr.dtype).max)
    if arr.dtype == bool:
        return 1.0
    return None


def to_unit(arr: np.ndarray) -> np.ndarray:
    """Integer codes scaled to [0, 1]; float data as it is (float32)."""
    cmax = full_scale(arr)
    out = arr.astype(np.float32)
    if cmax is not None:
        out /= np.float32(cmax)
    return out


def grey(arr: np.ndarray, dtype=None) -> np.ndarray:
    """H x W from H x W, H x W x 1, RGB or RGBA (Rec. 601 luma, alpha ignored): the one grey
    conversion of the project. With ``dtype`` the image is converted to it first and the grey
    is a contiguous array of it."""
    if dtype is not None:
        arr = np.asarray(arr, dtype=dtype)
    if arr.ndim == 2:
        out = arr
    elif arr.shape[2] in (1, 2):  # grey, or grey + alpha
        out = arr[:, :, 0]
    else:
        rgb = arr[:, :, :3]
        if rgb.dtype.kind != "f":
            rgb = rgb.astype(np.float32)
        out = rgb @ np.array([0.299, 0.587, 0.114], dtype=rgb.dtype)
    return out if dtype is None else np.ascontiguousarray(out, dtype=dtype)


# -- writing -----------------------------------------------------------------------------------

def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _text_chunks(meta: dict) -> bytes:
    out = b""
    for k, v in sorted((meta or {}).items()):
        key = str(k).encode("latin-1", "replace")[:79]
        text = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
        out += _png_chunk(b"tEXt", key + b"\0" + text.encode("ascii", "backslashreplace"))
    return out


def encode_png(arr: np.ndarray, meta: dict | None = None, level: int = 6) -> bytes:
    """PNG bytes of an 8- or 16-bit grey/RGB/RGBA array (RGB order), with tEXt metadata;
    ``level``: zlib's compression, 0 to 9 (outputs 6; the studio's previews, sent once over
    loopback, 1)."""
    import cv2

    img = np.ascontiguousarray(arr)
    if img.ndim == 3 and img.shape[2] == 3:
        img = img[:, :, ::-1]
    elif img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, [2, 1, 0, 3]]
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, int(level)])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    data = buf.tobytes()
    ihdr_end = 8 + 8 + 13 + 4  # signature + IHDR chunk
    return data[:ihdr_end] + _text_chunks(meta) + data[ihdr_end:]


def write_png(path, arr: np.ndarray, meta: dict | None = None):
    pathlib.Path(path).write_bytes(encode_png(arr, meta))


def write_jpg(path, arr: np.ndarray, quality: int = 95):
    import cv2

    img = np.ascontiguousarray(arr)
    if img.ndim == 3:
        img = img[:, :, ::-1]
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    pathlib.Path(path).write_bytes(buf.tobytes())


def write_tiff_float(path, arr: np.ndarray):
    import cv2

    ok, buf = cv2.imencode(".tif", np.ascontiguousarray(arr, dtype=np.float32))
    if not ok:
        raise RuntimeError("TIFF encoding failed")
    pathlib.Path(path).write_bytes(buf.tobytes())


def write_exr(path, channels: dict[str, np.ndarray], meta: dict | None = None):
    """Float32 channels (name -> H x W), ZIP compressed, text metadata in the header."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in sorted((meta or {}).items()):
        header[str(k)] = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
    chans = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    with OpenEXR.File(header, chans) as f:
        f.write(str(path))


def write_npy(path, arr: np.ndarray):
    with open(path, "wb") as fh:
        np.lib.format.write_array(fh, np.ascontiguousarray(arr), allow_pickle=False)


def png_text(path) -> dict:
    """The tEXt metadata of a PNG file (for tests and users inspecting outputs)."""
    data = pathlib.Path(path).read_bytes()
    pos, out = 8, {}
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        if kind == b"tEXt":
            k, _, v = body.partition(b"\0")
            out[k.decode("latin-1")] = v.decode("latin-1")
        pos += 12 + length
    return out


# -- the map types' writers --------------------------------------------------------------------

def to_codes(unit: np.ndarray, bits: int) -> np.ndarray:
    """[0, 1] floats to unsigned codes with rounding (8 or 16 bit)."""
    top = (1 << bits) - 1
    codes = np.rint(np.clip(unit, 0.0, 1.0) * top)
    return codes.astype(np.uint16 if bits == 16 else np.uint8)


@writer("normals", "png", doc="16-bit RGB, c = (n + 1) / 2 * 65535, background black")
def write_normals_png(path, normals, meta):
    fg = np.any(normals != 0, axis=2)
    codes = to_codes((normals + 1.0) * 0.5, 16)
    codes[~fg] = 0
    write_png(path, codes, meta)


@writer("normals", "exr", doc="float channels R, G, B = nx, ny, nz")
def write_normals_exr(path, normals, meta):
    write_exr(path, {"R": normals[..., 0], "G": normals[..., 1], "B": normals[..., 2]}, meta)


@writer("height", "exr", doc="one float channel Y, pixel units")
def write_height_exr(path, height, meta):
    write_exr(path, {"Y": height}, meta)


@writer("height", "png", doc="16-bit grey, min -> 0 and max -> 65535")
def write_height_png(path, height, meta):
    lo, hi = float(height.min()), float(height.max())
    unit = (height - lo) / (hi - lo) if hi > lo else np.zeros_like(height)
    write_png(path, to_codes(unit, 16),
              dict(meta, **{"relief:height_min": repr(lo), "relief:height_max": repr(hi)}))


@writer("height", "tif", "tiff", doc="float32 TIFF, pixel units")
def write_height_tif(path, height, meta):
    write_tiff_float(path, height)


@writer("gradient", "exr", doc="float channels X = dz/dx, Y = dz/dy")
def write_gradient_exr(path, gradient, meta):
    write_exr(path, {"X": gradient[..., 0], "Y": gradient[..., 1]}, meta)


@writer("mask", "png", doc="8-bit grey, object 255, background 0")
def write_mask_png(path, mask, meta):
    write_png(path, mask.astype(np.uint8) * 255, meta)


@writer("labels", "png", doc="grey, the label value (8-bit up to 255 labels, else 16-bit)")
def write_labels_png(path, labels, meta):
    top = int(labels.max(initial=0))
    if labels.min(initial=0) < 0 or top > 65535:
        raise ValueError("labels outside 0..65535 cannot be written as PNG; use .npy")
    write_png(path, labels.astype(np.uint8 if top <= 255 else np.uint16), meta)


@writer("image", "png", doc="8-bit grey or RGB")
def write_image_png(path, image, meta):
    write_png(path, to_codes(image, 8), meta)


@writer("image", "jpg", "jpeg", doc="8-bit JPEG, quality 95")
def write_image_jpg(path, image, meta):
    write_jpg(path, to_codes(image, 8))


@writer("image", "exr", doc="float R, G, B (or Y for grey)")
def write_image_exr(path, image, meta):
    if image.ndim == 2:
        write_exr(path, {"Y": image}, meta)
    else:
        write_exr(path, {"R": image[..., 0], "G": image[..., 1], "B": image[..., 2]}, meta)


@writer("normals", "npy", doc="the array as it is")
@writer("height", "npy", doc="the array as it is")
@writer("gradient", "npy", doc="the array as it is")
@writer("mask", "npy", doc="the array as it is")
@writer("labels", "npy", doc="the array as it is")
@writer("image", "npy", doc="the array as it is")
def write_map_npy(path, value, meta):
    write_npy(path, value)
