"""The relief as a printable solid: a watertight triangle mesh in millimetres.

The height field z (pixel units) becomes the top of a solid standing on a base plate. Geometry:

- One pixel spacing is ``s = width_mm / W`` millimetres. Pixel (row r, column c) covers the
  square ``[c s, (c+1) s] x [(H-r-1) s, (H-r) s]`` (x right, y up, row 0 at the top, as in the
  SPEC); the plate therefore spans exactly ``[0, width_mm] x [0, H s]``: X is ``width_mm``, Y
  follows the picture's aspect.
- The vertex grid sits at PIXEL CENTRES (one vertex per sample, no resampling), plus one ring of
  vertices on the picture's outer edge that repeats the nearest pixel's height (so the plate
  covers whole pixels, not just the span between the outer pixel centres).
- Heights map linearly: ``Z = base_mm + depth_mm * (z - z0) / (z1 - z0)`` with
  ``z0 = min(0, min z)`` and ``z1 = max z`` over the used pixels. Flat case (``z1 == z0``, e.g. an
  all-zero field): every top vertex sits at ``base_mm`` (a plain plate of that thickness).
- ``crop="plate"``: the whole rectangle. With a mask, background pixels are set to height 0 (the
  relief's ground level) and may hold NaN.
- ``crop="mask"``: the solid is cut along the silhouette. The mask is sampled at the vertices
  (pixel centres); the cut runs through the midpoints of grid edges joining a foreground and a
  background sample (marching squares, diagonal-only contacts kept apart), so its extents are
  exactly those of the mask's pixel squares; a cut point takes the height of its foreground end.
  Walls drop vertically from the cut to the bottom at Z = 0.
- The bottom is the plane Z = 0; all triangles are counter-clockwise seen from outside.

The topology is built directly with numpy and is closed (every edge shared by exactly two
triangles with opposite directions) by construction. manifold3d triangulates the flat bottom of
a cut solid from the outline loops alone (its triangulation keeps exactly the given edges, so it
closes against the walls) and checks solids in the tests and the benchmark (:func:`check_solid`).

Modules: :mod:`.solid` (the plate and cut solids), :mod:`.grid` (their cut top surface),
:mod:`.rtin` (the simplifier),
:mod:`.topology` (boundaries, loops, flat polygons, walls and bottoms, checks), :mod:`.raster`
(the top raster), :mod:`.forms` (sunken reliefs, shaped and fitted plates, rims), :mod:`.wrap`
(reliefs on cylinders, sphere caps and objects), :mod:`.unite` (a relief's shell united
with its object, the clear part of its surface kept out of the boolean), :mod:`.clearance`
(what stands clear above a set of triangles) and :mod:`.node` (the mesh and wrap
declarations). numba kernels are compiled on first use
(:mod:`nodes.jit`), and manifold3d and scipy are imported where they are used, so importing the
package imports none of them.

Simplification (``simplify_mm > 0``) is an adaptive height-field triangulation (a
right-triangulated irregular network, :func:`rtin_triangles`): a triangle is kept whole only
when the plane through its corners is within ``simplify_mm`` of EVERY height sample it covers,
so the vertical bound holds by construction at all pixel centres. The highest sample stays a
vertex (exact Z extent); the silhouette cut and the cells next to it stay at full resolution (the
horizontal outline is never moved); the flat bottom is triangulated coarsely. On a plate the
grid's far edges are clipped rather than refined, so any picture size costs the same. Measured
against manifold3d's edge-collapse simplification (``Manifold.simplify``, bench/bench_mesh.py):
manifold3d bounds how far the surface moves in 3D, not vertically, overshot the asked vertical
error about twofold, kept more triangles and took over ten times as long.
"""

from .node import mesh_node, relief_mesh
from .raster import raster_top, top_surface
from .rtin import rtin_triangles
from .solid import MAX_MM, MIN_BASE_MM, MIN_WIDTH_MM, build_solid, map_heights
from .topology import boundary_edges, check_solid, flat_polygons, to_manifold

__all__ = ["MAX_MM", "MIN_BASE_MM", "MIN_WIDTH_MM", "boundary_edges", "build_solid",
           "check_solid", "flat_polygons", "map_heights", "mesh_node", "raster_top",
           "relief_mesh", "rtin_triangles", "to_manifold", "top_surface"]
