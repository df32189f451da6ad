"""Mesh files: reading the common formats, and writing the project's own.

Reading (:func:`load_mesh`): OBJ, STL, PLY, OFF and glTF/GLB through trimesh, as one triangle
mesh (a scene's parts flattened with their placements). A file whose header promises more than
its bytes can hold (a truncated binary STL, a GLB of another length, a short OFF) is refused
before parsing; every problem is an :class:`graph.errors.InputFileError` naming the file.

Writing: STL (binary), OBJ, PLY (binary), 3MF and GLB. Small own writers, vectorised with numpy,
so that the same mesh always gives the same bytes (no timestamps, no random identifiers, fixed
number formatting and zip entry dates). Each format is one encoder ``(mesh, meta) -> bytes``
registered with :func:`mesh_format`, which makes it the engine's writer of ``mesh`` outputs with
that extension (:func:`graph.registry.writer`).

Units and axes: STL, OBJ, PLY and 3MF hold the mesh as it is, in millimetres, z up from the base
plate (3MF declares ``unit="millimeter"``; the others have no unit field, millimetres being what
slicers assume). GLB follows glTF 2.0, whose unit is the metre and whose up axis is +y: its
positions are ``(x, z, -y) / 1000`` (a rotation, so the outward winding is kept).

``meta`` (text key/values, e.g. the recipe hash) goes where the format has room for it: STL's
80-byte header (shortened), OBJ and PLY comments, 3MF metadata in a project namespace, glTF
``asset.extras``.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import zipfile

import numpy as np

from graph.errors import InputFileError, clip
from graph.registry import writer
from graph.types import Mesh, bounds

# -- reading -----------------------------------------------------------------------------------

READ_FORMATS = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")


def _check_mesh_header(path: str, ext: str, name: str):
    """Refuse, before parsing, a binary file whose header promises what the file cannot hold
    (a truncated binary STL, a GLB whose declared length is not the file's, an OFF declaring
    more vertices and faces than its bytes can list)."""
    import struct

    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(4096)
    if ext == ".stl":
        if size >= 84:
            count = struct.unpack("<I", head[80:84])[0]
            if 84 + 50 * count == size:
                return
        if head[:5].lower() == b"solid" and (b"facet" in head or size < 84):
            return  # ASCII STL
        if size < 84:
            raise InputFileError(f"{name}: a binary STL needs at least 84 bytes, the file has "
                                 f"{size}", field="path")
        raise InputFileError(f"{name}: truncated binary STL: its header declares {count} "
                             f"triangles ({84 + 50 * count} bytes), the file has {size} bytes",
                             field="path")
    if ext == ".glb":
        if size < 12 or head[:4] != b"glTF":
            raise InputFileError(f"{name}: not a GLB file (no glTF header)", field="path")
        declared = struct.unpack("<I", head[8:12])[0]
        if declared != size:
            raise InputFileError(f"{name}: the GLB header declares {declared} bytes, the file "
                                 f"has {size} (truncated or damaged)", field="path")
    if ext == ".off":
        counts = _off_counts(head)
        if counts is not None and 4 * (counts[0] + counts[1]) > size:
            raise InputFileError(f"{name}: truncated OFF: it declares {counts[0]} vertices and "
                                 f"{counts[1]} faces, more than {size} bytes can list",
                                 field="path")


def _off_counts(head: bytes):
    """(vertices, faces) declared by an OFF header, or None if it cannot be read."""
    tokens = []
    for line in head.decode("latin-1").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            tokens.extend(line.split())
        if len(tokens) >= 4:
            break
    if not tokens or not tokens[0].upper().endswith("OFF"):
        return None
    nums = tokens[1:3]
    try:
        return int(nums[0]), int(nums[1])
    except (IndexError, ValueError):
        return None


def _recording_resolver(path: str, seen: list):
    """trimesh's resolver for files beside ``path`` that notes every file it hands out (a
    glTF's buffers and images, an OBJ's material library and textures)."""
    from trimesh.resolvers import FilePathResolver

    class Recording(FilePathResolver):
        def get(self, name):
            import stat

            target = self.absolute(name)
            if target.exists() and not stat.S_ISREG(target.stat().st_mode):
                raise ValueError(f"{name} is not a regular file (a pipe or a device?)")
            data = super().get(name)
            try:
                seen.append((str(self.absolute(name)), name))
            except Exception:  # noqa: BLE001 - a name the resolver refused was not read
                pass
            return data

        def namespaced(self, namespace):
            return Recording(os.path.join(self.parent, namespace),
                             allow_anywhere=self.allow_anywhere)

    return Recording(path)


def load_mesh(path, ctx=None, *, to_view: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh (OBJ, STL, PLY, OFF, GLB/glTF) with trimesh as one mesh.

    A scene of several parts (GLB, multi-object OBJ) is flattened into one mesh with every
    part's placement applied. Polygons are triangulated by the reader.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    to_view : bool
        For a renderer: a model so small or large (extent outside 1e-30 .. 1e30) that
        products of its coordinates would under- or overflow is centred and scaled by a power
        of two. ``False`` keeps the file's coordinates (a solid measured in mm).

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Every other file the reader opens (a glTF's buffers and images, an OBJ's ``mtllib``) is
    reported through ``ctx.read_file``, so that it enters the node's cache key.

    Raises
    ------
    graph.errors.InputFileError
        The file is missing, of an unknown format, unreadable, or holds no triangles.
    """
    import trimesh

    path = os.fspath(path)
    name = os.path.basename(path)
    if not os.path.isfile(path):
        raise InputFileError(f"mesh file not found: {clip(path)}", field="path")
    ext = os.path.splitext(path)[1].lower()
    if ext not in READ_FORMATS:
        raise InputFileError(f"{name}: unsupported mesh format {ext or '(no extension)'!r}; "
                             f"expected one of {', '.join(READ_FORMATS)}", field="path")
    _check_mesh_header(path, ext, name)
    seen: list = []
    try:
        loaded = trimesh.load(path, force="mesh", process=False,
                              resolver=_recording_resolver(path, seen))
    except Exception as exc:  # trimesh raises many kinds of error on bad files
        raise InputFileError(f"cannot read mesh {clip(name, 80)}: {type(exc).__name__}: "
                             f"{clip(' '.join(str(exc).split()), 120)}",
                             field="path") from None
    faces = getattr(loaded, "faces", None)
    vertices = getattr(loaded, "vertices", None)
    if faces is None or vertices is None or len(faces) == 0:
        if ext == ".ply" and _ply_has_strips(path):
            raise InputFileError(f"{name} stores its surface as triangle strips (element "
                                 "tristrips), which are not supported: save it with faces "
                                 "(e.g. MeshLab's or Blender's PLY export)", field="path")
        raise InputFileError(f"{name} holds no triangles", field="path")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= len(vertices):
        raise InputFileError(f"{name}: malformed face list", field="path")
    if ext == ".off":
        with open(path, "rb") as fh:
            counts = _off_counts(fh.read(4096))
        if counts is not None and (len(vertices) < counts[0] or len(faces) < counts[1]):
            raise InputFileError(f"{name}: truncated OFF: it declares {counts[0]} vertices and "
                                 f"{counts[1]} faces, and holds {len(vertices)} and "
                                 f"{len(faces)}", field="path")
    if ctx is not None:
        for side, ref in seen:
            if os.path.abspath(side) != os.path.abspath(path):
                ctx.read_file(side, name=ref)
    return _usable(vertices, name, to_view), faces


def _usable(vertices: np.ndarray, name: str, to_view: bool = True) -> np.ndarray:
    """Vertices a renderer can work with: all finite, not all at one point, and (with
    ``to_view``: an orthographic view being independent of scale) brought to a size near 1 by
    a power of two when their extent is so small or large that products of coordinates would
    under- or overflow (a model in coordinates of about 1e-300)."""
    if not np.isfinite(vertices).all():
        raise InputFileError(f"{name}: some vertex coordinates are not finite", field="path")
    with np.errstate(over="ignore"):  # an extent past the largest float: refused below
        lo, hi = bounds(vertices)
        extent = float(np.max(hi - lo))
    if not extent > 0:
        raise InputFileError(f"{name}: every vertex is at the same point", field="path")
    if not math.isfinite(extent):
        raise InputFileError(f"{name}: the model is too large to measure", field="path")
    if to_view and not 1e-30 < extent < 1e30:
        centre = (hi + lo) / 2
        exponent = -math.frexp(extent)[1]
        vertices = np.ldexp(vertices - centre, exponent)
    return vertices


def _ply_has_strips(path) -> bool:
    """Whether a PLY file's header declares triangle strips (``element tristrips``), which
    trimesh does not read."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    end = head.find(b"end_header")
    return end >= 0 and any(line.split()[:2] == [b"element", b"tristrips"]
                            for line in head[:end].splitlines())


# -- writing -----------------------------------------------------------------------------------

_APP = "reliefgraph"
_ENCODERS: dict = {}  # extension -> encoder, filled by mesh_format


def mesh_format(ext: str, doc: str):
    """Decorator registering ``encode(mesh, meta=None) -> bytes`` as the mesh file format ``ext``.

    The encoder becomes the engine's writer of ``mesh`` outputs named ``*.ext``
    (:func:`graph.registry.writer`, described by ``doc``) and the one :func:`mesh_bytes` uses
    for ``ext``; it is returned unchanged.
    """

    def register(encode):
        def write(path, value, meta):
            with open(path, "wb") as fh:
                fh.write(encode(value, meta))

        write.__name__ = f"write_{ext}"
        write.__doc__ = f"Write a mesh as .{ext}."
        # fingerprinted as its encoder (the cache and the outputs' index key writers by their
        # code): this wrapper only writes the bytes, and a nested function would count as
        # this whole module, readers included
        write.__qualname__ = encode.__qualname__
        _ENCODERS[ext] = encode
        writer("mesh", ext, doc=doc)(write)
        return encode

    return register


def _clean(text) -> str:
    return " ".join(str(text).split())


def _meta_items(meta) -> list[tuple[str, str]]:
    items = sorted((meta or {}).items(), key=lambda kv: str(kv[0]))
    return [(_clean(k), _clean(v)) for k, v in items]


def _arrays(mesh: Mesh):
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    return v, f


def _face_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


@mesh_format("stl", doc="binary STL, mm")
def stl_bytes(mesh: Mesh, meta=None) -> bytes:
    """Binary STL: 80-byte header, triangle count, then normal, 3 vertices, attribute per face."""
    v, f = _arrays(mesh)
    text = f"{_APP} binary STL, units mm"
    for k, val in _meta_items(meta):
        text += f"; {k}={val}"
    header = text.encode("ascii", "replace")[:80].ljust(80, b" ")
    rec = np.zeros(len(f), dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                           ("a", "<u2")]))
    rec["n"] = _face_normals(v, f)
    rec["v"] = v[f]
    return header + np.uint32(len(f)).astype("<u4").tobytes() + rec.tobytes()


def _lit(text: str, n: int):
    b = np.frombuffer(text.encode(), dtype=np.uint8)
    return np.broadcast_to(b, (n, len(b))), np.ones((n, len(b)), dtype=bool)


def _digits(a: np.ndarray, width: int, pad: bool):
    """Decimal digits of non-negative integers as a (n, width) char block; without ``pad`` the
    leading zeros are masked out (one digit always stays)."""
    powers = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
    d = (a[:, None] // powers) % 10
    keep = np.ones(d.shape, dtype=bool) if pad else np.maximum.accumulate(d != 0, axis=1)
    keep[:, -1] = True
    return (d + 48).astype(np.uint8), keep


def _width(a: np.ndarray) -> int:
    return len(str(int(a.max()))) if a.size else 1


def _fixed(x: np.ndarray):
    """Numbers with six decimals, like ``%.6f`` (rounded half to even on the micro-unit),
    except that a negative number that rounds to zero is written ``0.000000``, without the
    sign ``%.6f`` keeps."""
    q = np.rint(np.abs(x) * 1e6).astype(np.int64)
    ip, fp = q // 1_000_000, q % 1_000_000
    sign = np.full((len(x), 1), ord("-"), dtype=np.uint8)
    neg = ((x < 0) & (q != 0))[:, None]
    ic, ik = _digits(ip, _width(ip), False)
    fc, fk = _digits(fp, 6, True)
    dot = np.full((len(x), 1), ord("."), dtype=np.uint8)
    return (np.concatenate([sign, ic, dot, fc], 1),
            np.concatenate([neg, ik, np.ones_like(neg), fk], 1))


def _integer(a: np.ndarray):
    return _digits(a.astype(np.int64), _width(a), False)


def _format_rows(parts, n: int) -> bytes:
    """Rows made of literal strings and formatted columns, packed without Python loops: each
    part is a str or a (chars, keep) block of n rows."""
    if n == 0:
        return b""
    blocks = [_lit(p, n) if isinstance(p, str) else p for p in parts]
    chars = np.concatenate([b[0] for b in blocks], axis=1)
    keep = np.concatenate([b[1] for b in blocks], axis=1)
    return chars[keep].tobytes()


@mesh_format("obj", doc="Wavefront OBJ, mm")
def obj_bytes(mesh: Mesh, meta=None) -> bytes:
    """Wavefront OBJ: ``v x y z`` lines (mm, six decimals) and 1-based ``f a b c`` lines."""
    v, f = _arrays(mesh)
    head = f"# {_APP} mesh, units mm\n"
    head += "".join(f"# {k}: {val}\n" for k, val in _meta_items(meta))
    head += f"# {len(v)} vertices, {len(f)} triangles\no relief\n"
    verts = _format_rows(["v ", _fixed(v[:, 0]), " ", _fixed(v[:, 1]), " ", _fixed(v[:, 2]),
                          "\n"], len(v))
    tris = _format_rows(["f ", _integer(f[:, 0] + 1), " ", _integer(f[:, 1] + 1), " ",
                         _integer(f[:, 2] + 1), "\n"], len(f))
    return head.encode() + verts + tris


@mesh_format("ply", doc="binary PLY, mm")
def ply_bytes(mesh: Mesh, meta=None) -> bytes:
    """Binary little-endian PLY with float32 x, y, z and uchar/int32 vertex index lists."""
    v, f = _arrays(mesh)
    lines = ["ply", "format binary_little_endian 1.0", f"comment {_APP} mesh, units mm"]
    lines += [f"comment {k}: {val}" for k, val in _meta_items(meta)]
    lines += [f"element vertex {len(v)}", "property float x", "property float y",
              "property float z", f"element face {len(f)}",
              "property list uchar int vertex_indices", "end_header"]
    head = ("\n".join(lines) + "\n").encode("ascii", "replace")
    rec = np.zeros(len(f), dtype=np.dtype([("n", "u1"), ("i", "<i4", 3)]))
    rec["n"] = 3
    rec["i"] = f
    return head + v.astype("<f4").tobytes() + rec.tobytes()


_3MF_CORE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
_3MF_META_NS = "https://reliefgraph.invalid/3mf/metadata"
_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" '
    'ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" '
    'ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    "</Types>\n")
_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>'
    "</Relationships>\n")


def _xml_attr(text: str) -> str:
    return (text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))


def _xml_name(key: str) -> str:
    """A metadata key as the local part of a namespaced 3MF metadata name."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", key)
    return name if name[:1].isalpha() or name[:1] == "_" else "_" + name


def threemf_model(mesh: Mesh, meta=None) -> bytes:
    """The 3D/3dmodel.model part of a 3MF package (unit millimetre, one object)."""
    v, f = _arrays(mesh)
    head = ['<?xml version="1.0" encoding="UTF-8"?>\n',
            f'<model unit="millimeter" xml:lang="en-US" xmlns="{_3MF_CORE}" '
            f'xmlns:rg="{_3MF_META_NS}">\n',
            f'<metadata name="Application">{_APP}</metadata>\n']
    head += [f'<metadata name="rg:{_xml_name(k)}">{_xml_attr(val)}</metadata>\n'
             for k, val in _meta_items(meta)]
    head.append('<resources>\n<object id="1" type="model">\n<mesh>\n<vertices>\n')
    body = io.BytesIO()
    body.write("".join(head).encode("utf-8"))
    body.write(_format_rows(['<vertex x="', _fixed(v[:, 0]), '" y="', _fixed(v[:, 1]),
                             '" z="', _fixed(v[:, 2]), '"/>\n'], len(v)))
    body.write(b"</vertices>\n<triangles>\n")
    body.write(_format_rows(['<triangle v1="', _integer(f[:, 0]), '" v2="', _integer(f[:, 1]),
                             '" v3="', _integer(f[:, 2]), '"/>\n'], len(f)))
    body.write(b'</triangles>\n</mesh>\n</object>\n</resources>\n'
               b'<build>\n<item objectid="1"/>\n</build>\n</model>\n')
    return body.getvalue()


@mesh_format("3mf", doc="3MF, unit millimetre")
def threemf_bytes(mesh: Mesh, meta=None) -> bytes:
    """A 3MF package: a zip with fixed entry dates and order, deflate-compressed."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in (("[Content_Types].xml", _CONTENT_TYPES.encode()),
                           ("_rels/.rels", _RELS.encode()),
                           ("3D/3dmodel.model", threemf_model(mesh, meta))):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            info.create_system = 3
            z.writestr(info, data, compresslevel=6)
    return buf.getvalue()


@mesh_format("glb", doc="binary glTF 2.0, metres, +y up")
def glb_bytes(mesh: Mesh, meta=None) -> bytes:
    """Binary glTF 2.0: one mesh, float32 positions (metres, +y up), uint32 indices."""
    v, f = _arrays(mesh)
    pos = (np.stack([v[:, 0], v[:, 2], -v[:, 1]], 1) / 1000.0).astype("<f4")
    idx = f.astype("<u4").ravel()
    pos_b, idx_b = pos.tobytes(), idx.tobytes()
    pad = (-len(pos_b)) % 4
    blob = pos_b + b"\0" * pad + idx_b
    blob += b"\0" * ((-len(blob)) % 4)
    lo, hi = (b.tolist() for b in bounds(pos))
    doc = {
        "asset": {"version": "2.0", "generator": _APP,
                  "extras": {"units": "metres, +y up (mm source / 1000)",
                             **{k: val for k, val in _meta_items(meta)}}},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "relief"}],
        "meshes": [{"name": "relief",
                    "primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": int(len(pos)), "type": "VEC3",
             "min": lo, "max": hi},
            {"bufferView": 1, "componentType": 5125, "count": int(idx.size), "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pos_b), "target": 34962},
            {"buffer": 0, "byteOffset": len(pos_b) + pad, "byteLength": len(idx_b),
             "target": 34963},
        ],
        "buffers": [{"byteLength": len(blob)}],
    }
    js = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()
    js += b" " * ((-len(js)) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    out = [np.array([0x46546C67, 2, total], dtype="<u4").tobytes(),
           np.array([len(js), 0x4E4F534A], dtype="<u4").tobytes(), js,
           np.array([len(blob), 0x004E4942], dtype="<u4").tobytes(), blob]
    return b"".join(out)


def mesh_bytes(mesh: Mesh, ext: str, meta=None) -> bytes:
    """The file contents of ``mesh`` in the format named by ``ext`` (one registered with
    :func:`mesh_format`)."""
    return _ENCODERS[ext.lower().lstrip(".")](mesh, meta)
