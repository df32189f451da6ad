"""Carving a relief on a 3-axis milling machine: what a tool reaches, and toolpaths to cut it.

The relief is placed in millimetres as the mesh node places it (:mod:`nodes.mesh`): x right
from the plate's left edge, y up from its lower edge, z up from the bed, the highest point at
``base_mm + depth_mm``. The modules:

- :mod:`.tools`: the tools (ball, flat, V-bit), their profile above the tip and their disc on
  a pixel grid;
- :mod:`.morphology`: on the samples, the drop-cutter of every pixel centre (a greyscale
  dilation by the negated profile) and what the tool sweeps (an erosion): the closing, what a
  tool cuts at zero stepover;
- :mod:`.reach`: the relief in mm, what the tool leaves, the largest ball that leaves nothing;
- :mod:`.dropcutter`: the exact drop-cutter on the relief's triangulated top (vertex, edge and
  facet contacts) and the surface a tool moving along straight lines leaves;
- :mod:`.toolpath`: raster finishing and roughing paths, the surface they leave, their figures;
- :mod:`.gcode`: a path as G-code in the subset GRBL, LinuxCNC and Mach3 all read;
- :mod:`.picture`: a path drawn over the shaded relief;
- :mod:`.node`: the ``carve`` and ``toolpath`` nodes.

numba kernels are compiled on first use (:mod:`nodes.jit`); importing the package imports
neither numba nor scipy.
"""

from .dropcutter import Surface, clearance, drop_cutter, relief_surface, sweep_segments
from .gcode import gcode, idle
from .morphology import closing, closing_at, swept, tip_heights
from .node import carve_node, toolpath_node
from .picture import path_picture
from .reach import Carved, ball_bracket, carve, largest_ball, smallest_ball, target_mm
from .toolpath import Program, Toolpath, finishing, merge, program, raster, replay, roughing
from .tools import KINDS, Tool, disc, structure

__all__ = ["KINDS", "Carved", "Program", "Surface", "Tool", "Toolpath", "ball_bracket", "carve",
           "carve_node", "clearance", "closing", "closing_at", "disc", "drop_cutter",
           "finishing", "gcode", "idle", "largest_ball", "merge", "path_picture", "program",
           "raster", "relief_surface", "replay", "roughing", "smallest_ball", "structure",
           "swept", "sweep_segments", "target_mm", "tip_heights", "toolpath_node"]
