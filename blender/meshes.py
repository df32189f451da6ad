"""Blender's side of a run: the object out as a PLY file, the relief back in as an object.

Out: the active object as evaluated (its modifiers applied: the depsgraph's ``evaluated_get``
and ``to_mesh``), triangulated (``loop_triangles``) and turned by its world matrix's rotation
and scale (not its location: the picture is orthographic and fitted to the model, so a move
changes nothing, and an unchanged model gives the same bytes, so the engine's cache is hit),
written as a binary PLY with numpy.

In: the solid's binary STL read with numpy, its corners welded (an STL repeats every corner in
each triangle; equal coordinates are one vertex, so the welded solid is closed), scaled from
millimetres to scene units (1 mm in the recipe is 1 mm in the scene whatever
``unit_settings.scale_length``), its origin at the plate's bottom centre; the height field
loaded as an image and packed into the blend file (the run's folder is removed afterwards).
"""

from __future__ import annotations

import json

import bpy
import numpy as np

GEOMETRY_TYPES = {"MESH", "CURVE", "SURFACE", "META", "FONT"}
_STL_RECORD = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])


def evaluated_triangles(obj, depsgraph):
    """``(vertices (V, 3) float32, faces (F, 3) int32)`` of ``obj`` with its modifiers, in
    world orientation and scale."""
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        mesh.calc_loop_triangles()
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        tri = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tri)
    finally:
        ev.to_mesh_clear()
    turn = np.array(ev.matrix_world, dtype=np.float64)[:3, :3]
    vertices = (co.reshape(-1, 3).astype(np.float64) @ turn.T).astype(np.float32)
    return vertices, tri.reshape(-1, 3)


def write_ply(path: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    """A binary little-endian PLY of float vertices and triangles."""
    header = ("ply\nformat binary_little_endian 1.0\ncomment reliefgraph Blender add-on\n"
              f"element vertex {len(vertices)}\nproperty float x\nproperty float y\n"
              f"property float z\nelement face {len(faces)}\n"
              "property list uchar int vertex_indices\nend_header\n").encode("ascii")
    rec = np.empty(len(faces), dtype=np.dtype([("n", "u1"), ("v", "<i4", 3)]))
    rec["n"] = 3
    rec["v"] = faces
    with open(path, "wb") as fh:
        fh.write(header)
        fh.write(np.ascontiguousarray(vertices, dtype="<f4").tobytes())
        fh.write(rec.tobytes())


def read_stl(path: str):
    """``(vertices (V, 3) float32, faces (F, 3) int64)`` of a binary STL, equal corners
    welded into one vertex (exactly equal coordinates, as the engine writes them)."""
    with open(path, "rb") as fh:
        data = fh.read()
    count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    if len(data) != 84 + 50 * count:
        raise ValueError(f"{path}: not a binary STL of {count} triangles")
    corners = np.frombuffer(data, dtype=_STL_RECORD, offset=84)["v"].reshape(-1, 3)
    bits = corners.view(np.uint32).astype(np.uint64)
    k1 = (bits[:, 0] << np.uint64(32)) | bits[:, 1]
    k2 = bits[:, 2]
    # one sort of a 64-bit mix of each corner's 96 bits, checked: if two different corners
    # share a mix (possible, never seen), the exact sort on both keys
    vertices, index = _group(corners, k1 ^ (k2 * np.uint64(0x9E3779B97F4A7C15)))
    if not np.array_equal(vertices[index], corners):
        vertices, index = _group(corners, k1, k2)
    return vertices, index.reshape(-1, 3)


def _group(corners: np.ndarray, *keys):
    """The distinct rows of ``corners`` by equal ``keys``, and each corner's row."""
    order = np.argsort(keys[0]) if len(keys) == 1 else np.lexsort(keys[::-1])
    first = np.zeros(len(order), dtype=bool)
    first[:1] = True
    for key in keys:
        k = key[order]
        first[1:] |= k[1:] != k[:-1]
    index = np.empty(len(order), dtype=np.int64)
    index[order] = np.cumsum(first) - 1
    return corners[order[first]], index


def mm_per_unit(scene) -> float:
    """Scene units per millimetre: a Blender unit is ``scale_length`` metres."""
    scale = float(scene.unit_settings.scale_length) or 1.0
    return 0.001 / scale


def new_mesh(name: str, vertices: np.ndarray, faces: np.ndarray):
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    mesh.loops.add(3 * len(faces))
    mesh.loops.foreach_set("vertex_index", np.ascontiguousarray(faces, dtype=np.int32).ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * len(faces), 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    return mesh


def solid_mesh(name: str, stl_path: str, scene):
    """The solid as a new mesh datablock in scene units, its origin at the plate's bottom
    centre; and its (x, y) extent in scene units."""
    vertices, faces = read_stl(stl_path)
    v = vertices.astype(np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    v[:, 0] -= 0.5 * (lo[0] + hi[0])
    v[:, 1] -= 0.5 * (lo[1] + hi[1])
    v[:, 2] -= lo[2]
    v *= mm_per_unit(scene)
    extent = (hi - lo) * mm_per_unit(scene)
    return new_mesh(name, v, faces), extent


def world_box(obj):
    """The world-space bounding box ``(lo, hi)`` of an object's evaluated bounds."""
    corners = np.array([tuple(c) for c in obj.bound_box], dtype=np.float64)
    m = np.array(obj.matrix_world, dtype=np.float64)
    world = corners @ m[:3, :3].T + m[:3, 3]
    return world.min(axis=0), world.max(axis=0)


def height_image(name: str, path: str):
    """The height field as an image datablock named ``name``, packed; an image of that name
    is replaced in place (every material or texture that used it uses the new one)."""
    image = bpy.data.images.load(path, check_existing=False)
    image.pack()
    try:
        image.colorspace_settings.name = "Non-Color"
    except TypeError:
        pass
    old = bpy.data.images.get(name)
    if old is not None and old != image:
        old.user_remap(image)
        bpy.data.images.remove(old)
    image.name = name
    image.filepath_raw = f"//{name}.exr"
    return image


def place(scene, source, name: str, mesh, extent):
    """The object ``name`` showing ``mesh``: made beside ``source`` (to its +X, standing on
    the same ground) and linked where the source is; or, if it exists, given the new mesh and
    left where it is."""
    obj = bpy.data.objects.get(name)
    if obj is not None and obj.type == "MESH":
        old = obj.data
        for material in old.materials:
            mesh.materials.append(material)
        old.user_remap(mesh)
        if old.users == 0:
            bpy.data.meshes.remove(old)
        mesh.name = name
        return obj, False
    mesh.name = name
    obj = bpy.data.objects.new(name, mesh)  # a name taken by another kind: Blender adds .001
    collections = list(source.users_collection) or [scene.collection]
    for coll in collections:
        coll.objects.link(obj)
    lo, hi = world_box(source)
    gap = 0.1 * max(hi[0] - lo[0], extent[0])
    obj.location = (hi[0] + gap + 0.5 * extent[0], 0.5 * (lo[1] + hi[1]), lo[2])
    return obj, True


def record(obj, report: dict, params: dict, recipe: str, image_name: str | None) -> None:
    """The run report in the object's custom properties: ``relief_report`` (the JSON text),
    ``relief_recipe``, ``relief_params`` (every ``--set``), ``relief_seconds`` and
    ``relief_status`` (by node), ``relief_height`` (the image's name)."""
    nodes = report.get("nodes", {})
    obj["relief_recipe"] = recipe
    obj["relief_params"] = {k: v for k, v in params.items()}
    obj["relief_seconds"] = {**{n: float(r.get("seconds") or 0.0) for n, r in nodes.items()},
                             **{f"stage_{k}": float(v) for k, v in
                                (report.get("seconds") or {}).items()}}
    obj["relief_status"] = {n: str(r.get("status")) for n, r in nodes.items()}
    obj["relief_report"] = json.dumps(report, sort_keys=True)
    if image_name:
        obj["relief_height"] = image_name
