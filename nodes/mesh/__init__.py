"""The relief as a printable solid: a watertight triangle mesh in millimetres.

The height field z (pixel units) becomes the top of a solid on a base plate, in the axes of
docs/conventions.md (x right, y up, row 0 at the top of the picture):

- One pixel spacing is ``s = width_mm / W``; pixel (row r, column c) covers the square
  ``[c s, (c+1) s] x [(H-r-1) s, (H-r) s]``, so the plate spans ``[0, width_mm] x [0, H s]``.
- The vertex grid sits at the pixel centres (no resampling), plus a ring on the picture's outer
  edge repeating the nearest pixel's height, so that the plate covers whole pixels.
- Heights map linearly: ``Z = base_mm + depth_mm * (z - z0) / (z1 - z0)`` with ``z0 = min(0,
  min z)`` and ``z1 = max z`` over the used pixels; a flat field gives a plate ``base_mm`` thick.
- ``crop="plate"``: the whole rectangle, the mask's background at height 0 (it may hold NaN).
  ``crop="mask"``: cut along the silhouette through the midpoints of the grid edges joining a
  foreground and a background sample (marching squares, diagonal contacts kept apart), so its
  extents are the mask's pixel squares'; walls drop from the cut to the bottom at Z = 0.
- Every triangle is counter-clockwise seen from outside and every edge shared by exactly two,
  in opposite directions: closed by construction. manifold3d triangulates a cut solid's flat
  bottom from its outline loops and checks the solids in the tests (:func:`check_solid`).

``simplify_mm > 0`` triangulates the top adaptively (a right-triangulated irregular network,
:func:`rtin_triangles`): a triangle is kept only when the plane through its corners is within
``simplify_mm`` of every sample it covers, so the vertical bound holds at every pixel centre;
the highest sample stays a vertex, the cut and its neighbouring cells stay at full resolution.
(manifold3d's edge-collapse simplification bounds the surface's move in 3D, not vertically.)

Modules: :mod:`.solid` (plate and cut solids), :mod:`.grid` (their cut top), :mod:`.rtin` (the
simplifier), :mod:`.topology` (loops, flat polygons, checks), :mod:`.raster` (the top raster),
:mod:`.forms` (sunken reliefs, shaped plates, rims), :mod:`.wrap` and :mod:`.unite` (reliefs on
cylinders, spheres and objects), :mod:`.clearance` (what stands clear above triangles) and
:mod:`.node` (the declarations); scipy and manifold3d are imported only where they are used.
"""

from .node import mesh_node, relief_mesh
from .raster import raster_top, top_surface
from .rtin import rtin_triangles
from .solid import MAX_MM, MIN_BASE_MM, MIN_WIDTH_MM, build_solid, map_heights
from .topology import boundary_edges, check_solid, flat_polygons, to_manifold

__all__ = ["MAX_MM", "MIN_BASE_MM", "MIN_WIDTH_MM", "boundary_edges", "build_solid",
           "check_solid", "flat_polygons", "map_heights", "mesh_node", "raster_top",
           "relief_mesh", "rtin_triangles", "to_manifold", "top_surface"]
