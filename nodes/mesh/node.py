"""The mesh node: a relief as a watertight solid in millimetres."""

from __future__ import annotations

import numpy as np

from graph.errors import InputDataError, ParamError
from graph.node import Choice, Float, In, List, Out, Path, declare
from graph.types import Mesh

from .forms import CROPS, PLATES, STYLES, form_solid
from .solid import MAX_MM, MIN_BASE_MM, MIN_WIDTH_MM, build_solid
from .topology import solid_problem

SURFACES = ("cylinder", "sphere", "mesh")


def relief_mesh(height: np.ndarray, mask: np.ndarray | None = None, *, width_mm: float = 100.0,
                depth_mm: float = 5.0, base_mm: float = 2.0, crop: str = "plate",
                simplify_mm: float = 0.0, style: str = "raised", groove_mm: float = 0.0,
                plate: str = "rectangle", corner_mm: float = 10.0, margin_mm: float = 0.0,
                rim_mm: float = 0.0, rim_height_mm: float | None = None, warn=None) -> Mesh:
    """Watertight solid of a relief (the mesh node's function).

    ``simplify_mm = 0`` keeps every sample (two triangles per grid cell); ``simplify_mm > 0``
    triangulates the top adaptively (:func:`nodes.mesh.rtin.rtin_triangles`) so that it stays
    within ``simplify_mm`` vertically of every height sample, and the bottom coarsely. The
    forms (``style``, ``plate``, ``crop: fit``, ``margin_mm``, ``rim_mm``) are described in
    :mod:`nodes.mesh.forms`; the raised relief on a rectangle or cut along the mask is
    :func:`nodes.mesh.solid.build_solid`.
    """
    plain = (style == "raised" and plate == "rectangle" and crop in ("plate", "mask")
             and margin_mm == 0 and rim_mm == 0)
    if plain:
        return build_solid(height, mask, width_mm=width_mm, depth_mm=depth_mm, base_mm=base_mm,
                           crop=crop, adaptive_mm=simplify_mm)
    return form_solid(height, mask, width_mm=width_mm, depth_mm=depth_mm, base_mm=base_mm,
                      crop=crop, simplify_mm=simplify_mm, style=style, groove_mm=groove_mm,
                      plate=plate, corner_mm=corner_mm, margin_mm=margin_mm, rim_mm=rim_mm,
                      rim_height_mm=rim_height_mm, warn=warn)


def _check_mesh(params, inputs):
    """Plan-time check of the combinations no single range refuses."""
    p = params.get
    width = p("width_mm", 100.0)
    if p("style") == "raised" and p("groove_mm", 0) > 0:
        raise ParamError("groove_mm is for style: sunken (the groove around a carving)",
                         field="groove_mm")
    if p("crop") == "mask" and p("plate", "rectangle") != "rectangle":
        raise ParamError(f"plate: {p('plate')} needs crop: plate or fit (crop: mask cuts along "
                         "the outline)", field="plate")
    if p("style") == "sunken" and p("crop") == "mask" and not p("margin_mm", 0) > 0:
        raise ParamError("style: sunken with crop: mask needs margin_mm > 0 (the plate around "
                         "the carving)", field="margin_mm")
    if p("crop") == "fit" and 2 * p("margin_mm", 0) >= width:
        raise ParamError(f"margin_mm {p('margin_mm'):g} on both sides is as wide as the plate "
                         f"(width_mm {width:g})", field="margin_mm")
    if 2 * p("rim_mm", 0) >= width:
        raise ParamError(f"rim_mm {p('rim_mm'):g} on both sides is wider than the plate "
                         f"(width_mm {width:g})", field="rim_mm")
    if p("plate") == "rounded" and 2 * p("corner_mm", 0) > width:
        raise ParamError(f"corner_mm {p('corner_mm'):g} is more than half the plate's width "
                         f"(width_mm {width:g})", field="corner_mm")


@declare("mesh", version="2", check=_check_mesh,
         inputs=[In("height", "height", doc="relief heights in pixel units"),
                 In("mask", "mask", optional=True,
                    doc="foreground: the object (crop: mask cuts along it, fit fits it)")],
         outputs=[Out("mesh", "mesh", doc="watertight solid in mm")],
         params=[Float("width_mm", 100.0, "X extent of the plate in mm (Y follows the aspect; "
                       "crop: mask: the picture's width)", ge=MIN_WIDTH_MM, le=MAX_MM),
                 Float("depth_mm", 5.0, "relief depth in mm (above the plate; sunken: below "
                       "its top)", ge=0, le=MAX_MM),
                 Float("base_mm", 2.0, "thickness of the base plate in mm", ge=MIN_BASE_MM,
                       le=MAX_MM),
                 Choice("crop", "plate", CROPS,
                        "plate: the whole picture; mask: cut along the mask's outline; fit: "
                        "the plate fitted to the mask's bounding box plus margin_mm"),
                 Float("simplify_mm", 0.0, "largest vertical deviation of a simplified top "
                       "(0 = keep every sample)", ge=0, le=MAX_MM),
                 Choice("style", "raised", STYLES, "raised: the object stands on the plate; "
                        "sunken: carved into it, the plate's top the highest level"),
                 Float("groove_mm", 0.0, "sunken: width of a groove at the relief's ground "
                       "level around the outline", ge=0, le=MAX_MM),
                 Choice("plate", "rectangle", PLATES, "the plate's outline, inscribed in its "
                        "rectangle (crop: plate or fit)"),
                 Float("corner_mm", 10.0, "plate: rounded: corner radius in mm", ge=0,
                       le=MAX_MM),
                 Float("margin_mm", 0.0, "crop: fit: margin around the bounding box; crop: "
                       "mask: offset of the outline, in mm", ge=0, le=MAX_MM),
                 Float("rim_mm", 0.0, "width of a raised frame along the plate's edge in mm "
                       "(0 = none)", ge=0, le=MAX_MM),
                 Float("rim_height_mm", None, "the rim's height above the plate's top in mm "
                       "(default depth_mm)", ge=0, le=MAX_MM, nullable=True)])
def mesh_node(height, mask, width_mm, depth_mm, base_mm, crop, simplify_mm, style, groove_mm,
              plate, corner_mm, margin_mm, rim_mm, rim_height_mm, ctx):
    """Watertight, outward-facing solid: the relief on a base plate, in millimetres."""
    if crop in ("mask", "fit") and mask is None:
        ctx.warn(f"crop: {crop} without a mask input: the whole rectangle is used")
    if style == "sunken" and (mask is None or not mask.any()):
        ctx.warn("style: sunken without a foreground in the mask: the whole field is carved, "
                 "which is the raised relief's shape")
    if crop == "plate" and mask is not None and not mask.any():
        ctx.warn("the mask is empty: the solid is a plain base plate")
    elif np.isfinite(height).all() and np.ptp(height) == 0:
        ctx.warn("the height field is flat: the solid is a plain base plate")
    with ctx.progress(1, "solid") as bar:
        solid = relief_mesh(height, mask, width_mm=width_mm, depth_mm=depth_mm,
                            base_mm=base_mm, crop=crop, simplify_mm=simplify_mm, style=style,
                            groove_mm=groove_mm, plate=plate, corner_mm=corner_mm,
                            margin_mm=margin_mm, rim_mm=rim_mm, rim_height_mm=rim_height_mm,
                            warn=ctx.warn)
        bar.update(1)
    checked(solid, width_mm=width_mm, depth_mm=depth_mm, base_mm=base_mm, crop=crop,
            simplify_mm=simplify_mm, style=style, plate=plate, margin_mm=margin_mm,
            rim_mm=rim_mm)
    return solid


def checked(solid, **params):
    """``solid``, unless it is not a printable solid (:func:`topology.solid_problem`): then
    the node fails with one line naming the params it was made with."""
    why = solid_problem(solid)
    if why:
        used = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                         for k, v in params.items() if v is not None)
        raise InputDataError(f"the solid made is not printable: {why} (made with {used})")
    return solid


def _check_wrap(params, inputs):
    """Plan-time check: the surface's own limits, and a target that is a closed solid."""
    p = params.get
    surface = p("surface", "cylinder")
    if surface == "sphere" and p("angle_deg", 360.0) >= 360:
        raise ParamError("a sphere cap needs angle_deg below 360 (it must have a rim)",
                         field="angle_deg")
    if surface in ("cylinder", "sphere") and p("wall_mm", 0) >= p("radius_mm", 40.0):
        raise ParamError(f"wall_mm {p('wall_mm'):g} must be less than radius_mm "
                         f"{p('radius_mm'):g}", field="wall_mm")
    if surface in ("cylinder", "sphere"):
        import math

        arc = p("radius_mm", 40.0) * math.radians(p("angle_deg", 360.0))
        if arc < MIN_WIDTH_MM:
            raise ParamError(f"angle_deg {p('angle_deg', 360.0):g} at radius_mm "
                             f"{p('radius_mm', 40.0):g} is an arc of {arc:.3g} mm: at least "
                             f"{MIN_WIDTH_MM:g} mm is needed for a solid", field="angle_deg")
    if surface != "mesh" and p("simplify_mm", 0) > 0:
        raise ParamError("simplify_mm is for surface: mesh", field="simplify_mm")
    if surface == "mesh":
        if p("target") is None:
            raise ParamError("surface: mesh needs target (an OBJ, STL or PLY file)",
                             field="target")
        if not p("wall_mm", 0) > 0:
            raise ParamError("surface: mesh needs wall_mm > 0 (how far the relief's shell "
                             "reaches into the object)", field="wall_mm")
        if not any(abs(float(x)) > 0 for x in p("direction", [0, 0, -1])):
            raise ParamError("direction must not be the zero vector", field="direction")
        import pathlib

        if pathlib.Path(p("target")).is_file():
            from graph.errors import InputFileError

            from .wrap import load_target

            try:
                load_target(p("target"))
            except InputFileError as exc:
                raise ParamError(str(exc).split(": ", 1)[-1], field="target") from None


@declare("wrap", version="1", check=_check_wrap,
         inputs=[In("height", "height", doc="relief heights in pixel units"),
                 In("mask", "mask", optional=True, doc="foreground (the background lies on "
                    "the surface; surface: mesh: only the foreground is placed)")],
         outputs=[Out("mesh", "mesh", doc="watertight solid in mm")],
         params=[Choice("surface", "cylinder", SURFACES, "cylinder, sphere (a cap) or mesh "
                        "(the target object)"),
                 Float("radius_mm", 40.0, "cylinder, sphere: radius of the surface in mm",
                       ge=MIN_WIDTH_MM, le=MAX_MM),
                 Float("angle_deg", 360.0, "cylinder: the arc the picture's width covers; "
                       "sphere: the cap's angular diameter", gt=0.0, le=360.0),
                 Float("depth_mm", 3.0, "the relief's height above the surface in mm",
                       ge=0.0, le=MAX_MM),
                 Float("wall_mm", 2.0, "thickness under the surface in mm (0: filled to the "
                       "axis; mesh: depth of the shell into the object)", ge=0.0, le=MAX_MM),
                 Path("target", "surface: mesh: the object (OBJ, STL or PLY, a closed solid)"),
                 List("direction", [0.0, 0.0, -1.0], "surface: mesh: the projection's "
                      "direction [x, y, z]", length=3, ge=-1.0, le=1.0),
                 List("center", None, "surface: mesh: a point [x, y, z] mm on the line of the "
                      "picture's centre (default the target's box centre)", length=3,
                      nullable=True, ge=-MAX_MM, le=MAX_MM),
                 Float("width_mm", None, "surface: mesh: the picture's width in mm (default "
                       "0.8 x the target's width across the projection)", ge=MIN_WIDTH_MM,
                       le=MAX_MM, nullable=True),
                 Float("simplify_mm", 0.0, "surface: mesh: largest deviation along the "
                       "projection of a simplified relief (0 = keep every sample)", ge=0.0,
                       le=MAX_MM)])
def wrap_node(height, mask, surface, radius_mm, angle_deg, depth_mm, wall_mm, target,
              direction, center, width_mm, simplify_mm, ctx):
    """The relief on a cylinder, a sphere cap or an object: one watertight solid in mm."""
    from .wrap import load_target, relief_depths, wrap_cylinder, wrap_mesh, wrap_sphere

    with ctx.progress(1, f"wrap on {surface}") as bar:
        z_mm = relief_depths(height, mask, depth_mm)
        if surface == "cylinder":
            solid = wrap_cylinder(z_mm, radius_mm, angle_deg, wall_mm)
        elif surface == "sphere":
            solid = wrap_sphere(z_mm, radius_mm, angle_deg, wall_mm)
        else:
            fg = np.ones(z_mm.shape, bool) if mask is None else np.asarray(mask, bool)
            solid = wrap_mesh(z_mm, fg, load_target(target), direction, center, width_mm,
                              wall_mm, simplify_mm)
        bar.update(1)
    return checked(solid, surface=surface, radius_mm=radius_mm, angle_deg=angle_deg,
                   depth_mm=depth_mm, wall_mm=wall_mm, width_mm=width_mm,
                   simplify_mm=simplify_mm)
