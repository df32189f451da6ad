"""A node's output as a picture the page can show (H x W x 3 uint8, then PNG).

- normals: RGB = (n + 1) / 2, background dark grey;
- height: Lambert shading with a movable light (azimuth, elevation in degrees);
- gradient: the magnitude |(dz/dx, dz/dy)|, scaled by its 99th percentile;
- mask: white on black; labels: one colour per label;
- image: as it is (grey or RGB, clipped to [0, 1]);
- mesh: rendered along -z with the project's rasteriser, then shaded like a height field's
  normals.

Pictures larger than ``longest`` pixels a side are subsampled (every k-th pixel) first.

The 3D view's meshes come from here too: a relief's solid as the ``mesh`` node makes it
(:func:`relief_solid`; a display copy from every k-th sample, so that the view updates
before the exact solid is made), as a GLB with the facts the page shows (:func:`glb_answer`),
and heights in mm as the ``mesh`` node maps them (:func:`height_mm`).
"""

from __future__ import annotations

import numpy as np

from graph.types import Mesh, bounds

BACKGROUND = 40


def _subsample(arr: np.ndarray, longest: int) -> np.ndarray:
    step = max(1, -(-max(arr.shape[:2]) // max(1, longest)))
    return arr[::step, ::step] if step > 1 else arr


def _grey(v: np.ndarray) -> np.ndarray:
    g = (np.clip(np.nan_to_num(v, nan=0.0), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    return np.repeat(g[:, :, None], 3, axis=2)


def _lambert_normals(n: np.ndarray, azimuth: float, elevation: float) -> np.ndarray:
    from nodes.shade import light_direction

    light = np.asarray(light_direction(azimuth, elevation), dtype=np.float32)
    return np.clip(n @ light, 0.0, 1.0)


def _palette(k: int) -> np.ndarray:
    i = np.arange(k, dtype=np.float64)
    hue = (i * 0.618033988749895) % 1.0
    rgb = np.stack([np.abs(hue * 6 - 3) - 1, 2 - np.abs(hue * 6 - 2), 2 - np.abs(hue * 6 - 4)], 1)
    out = (np.clip(rgb, 0, 1) * 200 + 40).astype(np.uint8)
    if k:
        out[0] = BACKGROUND
    return out


def picture(ptype: str, value, *, azimuth: float = 315.0, elevation: float = 45.0,
            longest: int = 1024) -> np.ndarray:
    """The RGB picture (uint8) that shows ``value`` of port type ``ptype``."""
    if ptype == "mesh" or isinstance(value, Mesh):
        return _mesh_picture(value, azimuth, elevation, longest)
    arr = _subsample(np.asarray(value), longest)
    if ptype == "normals":
        fg = np.einsum("ijk,ijk->ij", arr, arr) > 0.25
        rgb = ((np.clip(arr, -1, 1) + 1.0) * 127.5 + 0.5).astype(np.uint8)
        rgb[~fg] = BACKGROUND
        return rgb
    if ptype == "height":
        from nodes.shade import lambert_shade

        h = np.asarray(value, dtype=np.float32)
        shade = _subsample(lambert_shade(h, azimuth, elevation), longest)
        rgb = _grey(shade)
        rgb[~np.isfinite(arr)] = BACKGROUND
        return rgb
    if ptype == "gradient":
        mag = np.sqrt(np.nansum(np.asarray(arr, dtype=np.float64) ** 2, axis=2))
        top = float(np.percentile(mag, 99)) if mag.size else 0.0
        return _grey(mag / top if top > 0 else mag)
    if ptype == "mask":
        return _grey(arr.astype(np.float32))
    if ptype == "labels":
        labels = arr.astype(np.int64)
        k = int(labels.max()) + 1 if labels.size else 1
        return _palette(max(k, 1))[np.clip(labels, 0, None)]
    if ptype == "image":
        if arr.ndim == 2:
            return _grey(arr)
        return (np.clip(np.nan_to_num(arr), 0, 1) * 255.0 + 0.5).astype(np.uint8)
    raise ValueError(f"no preview for type {ptype!r}")


def _mesh_picture(mesh: Mesh, azimuth, elevation, longest) -> np.ndarray:
    from nodes.render_mesh import render_mesh

    r = render_mesh(mesh.vertices, mesh.faces, size=min(int(longest), 1024), up="y", pitch=-35.0,
                    margin=0.05)
    shade = _lambert_normals(r.normals, azimuth, elevation)
    rgb = _grey(shade * 0.85 + 0.15)
    rgb[~r.mask] = BACKGROUND
    return rgb


def preview_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of a preview, fast compression (sent once over loopback). A grey picture (its
    three channels equal: the shading of a height, a mask) is written as one channel, the same
    picture in a third of the bytes to compress and to decode."""
    from nodes.imageio import encode_png

    arr = np.asarray(rgb)
    if arr.ndim == 3 and arr.shape[2] == 3 and np.array_equal(arr[..., 0], arr[..., 1]) \
            and np.array_equal(arr[..., 1], arr[..., 2]):
        arr = arr[..., 0]
    return encode_png(arr, level=1)


# -- meshes for the 3D view ------------------------------------------------------------------
#: A display copy of a relief's solid has at most this many samples along its longest side.
DISPLAY_SAMPLES = 256
MESH_NODE = "mesh"  # the node type whose defaults make a height's relief


def display_step(shape) -> int:
    """Every k-th sample of a height field of ``shape`` makes its display copy (1: none)."""
    return max(1, -(-max(shape[:2]) // DISPLAY_SAMPLES))


def relief_solid(height, mask, params: dict, step: int = 1) -> Mesh:
    """The solid the ``mesh`` node makes of ``height`` (and ``mask``) with ``params``, from
    every ``step``-th sample (a display copy, ``step > 1``: the same plate, coarser; a
    simplified top is then a plain grid)."""
    from nodes.mesh.node import relief_mesh

    if step > 1:
        height = np.ascontiguousarray(np.asarray(height)[::step, ::step])
        mask = None if mask is None else np.ascontiguousarray(np.asarray(mask)[::step, ::step])
        params = {**params, "simplify_mm": 0.0}
    return relief_mesh(height, mask, **params)


def glb_answer(mesh: Mesh, checked: bool = False) -> tuple[bytes, dict]:
    """The mesh as the GLB writer writes it (metres, +y up) and the facts the page shows:
    triangles, watertight (``yes`` or ``no: why``), the binary STL's size, the extent in mm.
    ``checked``: the mesh is known to be a printable solid (a ``mesh`` node's: that node fails
    on any other), so it is not checked again."""
    from nodes.mesh.topology import solid_problem
    from nodes.mesh_io import glb_bytes

    why = None if checked else solid_problem(mesh)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    lo, hi = bounds(v)
    ext = hi - lo
    n = int(len(mesh.faces))
    headers = {"X-Relief-Triangles": str(n),
               "X-Relief-Watertight": "yes" if why is None else _ascii(f"no: {why}"),
               "X-Relief-STL-Bytes": str(84 + 50 * n),
               "X-Relief-Extent-mm": " ".join(f"{x:.6g}" for x in ext)}
    return glb_bytes(mesh), headers


def height_mm(height, mask, params: dict):
    """Heights in mm as the ``mesh`` node maps them (a raised relief: the plate's top
    ``base_mm``, the highest sample ``base_mm + depth_mm``), NaN where the solid has no top;
    and the pixel's size in mm. None for the forms whose mapping differs (``style: sunken``,
    ``crop: fit``, a margin or a rim)."""
    from nodes.mesh.solid import checked_heights

    p = params
    if p.get("style") != "raised" or p.get("crop") not in ("plate", "mask") \
            or p.get("margin_mm") or p.get("rim_mm"):
        return None
    zmm, used, _ = checked_heights(height, mask, p["width_mm"], p["depth_mm"], p["base_mm"],
                                   p["crop"])
    out = zmm.astype(np.float32)
    out[~used] = np.nan
    return out, p["width_mm"] / zmm.shape[1]


def _ascii(text: str) -> str:
    text = " ".join(str(text).split())
    return text.encode("ascii", "replace").decode()[:300]
