"""Embedded sample scenes: procedural 3D models made with manifold3d, no downloaded data.

The paper's figures start from normal images of 3D models; these scenes stand in for them so
that every recipe runs on the project's own data:

- ``golf``: a golf ball (42.67 mm) with 336 spherical dimples, the detail source of Fig. examples
  (g, h) and of detail transfer;
- ``torus``: a ring lying in the picture plane, Fig. torus (gradients near silhouettes);
- ``star_dome``: a faceted five-pointed star laid over a semisphere, Fig. golf ("a pentagram
  is imposed on a semisphere");
- ``scene``: a small composition on a rounded plate (a ball, a ring, a tilted cube, a cone and
  a circle of half-sunk beads), for the headline demo.

All of them are built in millimetres with +z toward the viewer, so that the default view of
:func:`nodes.render_mesh.render_mesh` (up = y, looking along -z) shows them as a relief shows
its subject; the files written by :func:`write_samples` render the same way. Every scene is one
watertight manifold (manifold3d reports no error).
"""

from __future__ import annotations

import functools
import math
import pathlib

import numpy as np

from graph.node import Choice, Out, Path, declare
from graph.types import Mesh, freeze

from .mesh_io import load_mesh
from .render_mesh import VIEW_PARAMS, find_up, outputs_of, render_mesh

SAMPLES = ("golf", "torus", "star_dome", "scene")


def _fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` nearly evenly spread unit vectors (the golden-angle spiral)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - z * z)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _golf():
    """A sphere of radius 21.335 mm whose surface is pushed in by 336 spherical-cap dimples."""
    import manifold3d as m
    from scipy.spatial import cKDTree

    radius = 21.335
    centres = _fibonacci_sphere(336)
    tree = cKDTree(centres)
    spacing = float(np.min(tree.query(centres, k=2)[0][:, 1])) * radius
    a = 0.47 * spacing  # dimple footprint radius: neighbouring dimples never overlap
    depth = 0.16 * a  # a cap 0.08 of its width deep
    rho = (a * a + depth * depth) / (2 * depth)  # radius of the cap's sphere

    def warp(p):
        p = np.asarray(p, dtype=np.float64)
        r = np.linalg.norm(p, axis=1, keepdims=True)
        unit = p / r
        dist, _ = tree.query(unit)
        t = 2 * radius * np.arcsin(np.clip(dist / 2, 0, 1))  # arc length to the nearest centre
        t = np.minimum(t, a)
        dent = np.sqrt(np.maximum(rho * rho - t * t, 0.0)) - (rho - depth)
        return unit * (radius - np.maximum(dent, 0.0))[:, None]

    return m.Manifold.sphere(radius, 400).warp_batch(warp)


def _torus(major: float = 30.0, minor: float = 12.0, segments: int = 192):
    """A ring in the xy-plane (its hole faces the viewer)."""
    import manifold3d as m

    circle = m.CrossSection.circle(minor, segments // 2).translate((major, 0.0))
    return m.Manifold.revolve(circle, segments)


def _star_polygon(outer: float, inner: float, points: int = 5) -> np.ndarray:
    ang = math.pi / 2 + np.arange(2 * points) * math.pi / points
    rad = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
    return np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


def _star_dome():
    """A semisphere (radius 40 mm) with a faceted pentagram (7 mm high) laid over it."""
    import manifold3d as m

    radius = 40.0
    dome = m.Manifold.sphere(radius, 256).trim_by_plane((0.0, 0.0, 1.0), 0.0)
    star = m.CrossSection([_star_polygon(27.0, 11.0)])
    # A star pyramid (its ten facets meet in ridges from the tips and valleys from the notches)
    # on a low prism whose steep wall cuts the dome along a clean outline.
    pyramid = m.Manifold.extrude(star, 6.0, scale_top=(0.0, 0.0)).translate((0.0, 0.0, 0.98))
    plinth = m.Manifold.extrude(star, 2.5).translate((0.0, 0.0, -1.5))

    def onto_dome(p):
        p = np.array(p, dtype=np.float64)
        p[:, 2] += np.sqrt(np.maximum(radius * radius - p[:, 0] ** 2 - p[:, 1] ** 2, 0.0))
        return p

    star3d = (pyramid + plinth).refine_to_length(0.6).warp_batch(onto_dome)
    return dome + star3d


def _scene():
    """A rounded plate 110 x 80 x 4 mm with a few objects standing on it."""
    import manifold3d as m

    w, h, t, r = 110.0, 80.0, 4.0, 8.0
    corner = m.CrossSection.circle(r, 48)
    outline = m.CrossSection.batch_hull(
        [corner.translate((sx * (w / 2 - r), sy * (h / 2 - r))) for sx in (-1, 1) for sy in (-1, 1)])
    plate = m.Manifold.extrude(outline, t)
    ball = m.Manifold.sphere(14.0, 160).translate((-30.0, 12.0, t + 7.0))
    ring = _torus(12.0, 4.5, 128).translate((22.0, 16.0, t + 2.0))
    cube = (m.Manifold.cube((18.0, 18.0, 18.0), center=True).rotate((35.0, 30.0, 20.0))
            .translate((-28.0, -18.0, t + 4.0)))
    cone = m.Manifold.cylinder(18.0, 11.0, 0.0, 96).translate((8.0, -18.0, t - 1.0))
    bumps = [m.Manifold.sphere(4.0, 64).translate(
        (38.0 + 10.0 * math.cos(k * math.pi / 3), -20.0 + 10.0 * math.sin(k * math.pi / 3), t))
        for k in range(6)]
    return m.Manifold.batch_boolean([plate, ball, ring, cube, cone, *bumps], m.OpType.Add)


_BUILDERS = {"golf": _golf, "torus": _torus, "star_dome": _star_dome, "scene": _scene}


def build_manifold(name: str):
    """The manifold3d solid of sample ``name`` (one of :data:`SAMPLES`)."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown sample {name!r}; expected one of {', '.join(SAMPLES)}")
    return _BUILDERS[name]()


@functools.lru_cache(maxsize=None)
def build_sample(name: str) -> Mesh:
    """The triangle mesh of sample ``name`` in millimetres, +z toward the viewer (read-only
    arrays; built once per process)."""
    solid = build_manifold(name)
    mesh = solid.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    return freeze(Mesh(vertices, faces))


def write_obj(path, mesh: Mesh, comment: str = "") -> None:
    """Write ``mesh`` as a Wavefront OBJ with the project's OBJ writer, atomically
    (deterministic text: same mesh, same bytes)."""
    from graph.files import atomic_path

    from .mesh_io import obj_bytes

    with atomic_path(path) as tmp:
        tmp.write_bytes(obj_bytes(mesh, {"sample": comment} if comment else None))


def write_samples(folder, names=SAMPLES) -> list[pathlib.Path]:
    """Write every sample scene as ``<folder>/<name>.obj`` (millimetres, +z toward the viewer,
    up = y); returns the paths written."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name in names:
        path = folder / f"{name}.obj"
        write_obj(path, build_sample(name),
                  f"reliefgraph sample scene '{name}' (millimetres, +z toward the viewer, up y)")
        out.append(path)
    return out


@declare("sample", version="1",
         outputs=[Out("normals", "normals", "unit normals facing the viewer, background zero"),
                  Out("height", "height", "visible depth in pixel units, lowest point 0"),
                  Out("mask", "mask", "true where the scene covers the pixel centre")],
         params=[Choice("name", "golf", SAMPLES, "which built-in scene"),
                 Path("path", "a mesh file (OBJ/STL/PLY/OFF/GLB) to render instead of the "
                      "built-in scene, so that any recipe starting here takes your model")]
         + VIEW_PARAMS)
def sample_node(name, path, size, up, yaw, pitch, roll, margin, smooth, crease, ctx):
    """A built-in procedural 3D scene (golf, torus, star_dome, scene) rendered like
    render_mesh; with ``path``, that mesh file instead."""
    if path is not None:
        vertices, faces = load_mesh(path, ctx)  # its errors name the file and field "path"
        if up == "auto":
            up = find_up(vertices, faces, path)
    else:
        mesh = build_sample(name)
        vertices, faces = mesh.vertices, mesh.faces
        if up == "auto":
            up = "y"  # the built-in scenes are made facing the viewer, y up
    return outputs_of(render_mesh(vertices, faces, size=size, up=up, yaw=yaw,
                                  pitch=pitch, roll=roll, margin=margin, smooth=smooth,
                                  crease=crease,
                                  max_pixels=ctx.max_pixels))
