"""Benchmark: the mesh node's forms and the wrap node at 1024 x 1024, against the naive route.

The naive route, timed in the same run, is what one would do without the forms: a
full-resolution grid solid of the relief (every sample a vertex, top, bottom and walls), then
manifold3d booleans to shape it (intersect with the plate's outline, add a rim, subtract the
carving, subtract the inner cylinder or sphere of a shell, unite with the object). Ours builds
each form closed by construction (manifold3d only triangulates flat bottoms, and for the
relief on an object makes the one union, with the part of the relief's surface that stands
clear of the object left out of it and put back: nodes/mesh/unite.py). Every result is checked
watertight with manifold3d.
Then the peak memory of each form of ours at 2048 x 2048 (Python allocations, numpy arrays
included, through tracemalloc; manifold3d's own C++ memory is not counted).

Run: .venv/bin/python bench/bench_forms.py
"""

from __future__ import annotations

import time

import numpy as np

from common import machine, peak_python_memory, table, write_section

from graph.types import Mesh
from nodes.mesh import build_solid, check_solid, relief_mesh, to_manifold
from nodes.mesh.wrap import relief_depths, wrap_cylinder, wrap_mesh, wrap_sphere

N = int(__import__("os").environ.get("BENCH_FORMS_N", 1024))
WIDTH, DEPTH, BASE = 100.0, 5.0, 2.0
R_CYL, R_SPH, WALL = 40.0, 40.0, 3.0


def field(n):
    yy, xx = np.mgrid[0:n, 0:n] / n
    r2 = ((xx - 0.5) ** 2 + (yy - 0.48) ** 2) / 0.38 ** 2
    mask = r2 < 1
    z = 100 * np.sqrt(np.clip(1 - r2, 0, 1)) + 8 * np.sin(xx * 50) * np.cos(yy * 37)
    return np.where(mask, z, 0.0).astype(np.float32), mask


def mf(mesh):
    return to_manifold(mesh)


def as_mesh(m):
    out = m.to_mesh64()
    return Mesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts, np.int64))


def prism(cross_section, height):
    return cross_section.extrude(height)


def naive_ellipse(z, mask):
    import manifold3d as m3

    plate = mf(build_solid(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE))
    disc = m3.CrossSection.circle(WIDTH / 2, 720).translate([WIDTH / 2, WIDTH / 2])
    return plate ^ prism(disc, BASE + DEPTH + 1)


def naive_rounded_rim(z, mask):
    import manifold3d as m3

    plate = mf(build_solid(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE))
    outer = m3.CrossSection.square([WIDTH - 20, WIDTH - 20]).offset(10, m3.JoinType.Round, 2,
                                                                     180).translate([10, 10])
    inner = outer.offset(-4, m3.JoinType.Round, 2, 180)
    rim = prism(outer - inner, BASE + DEPTH)
    return (plate ^ prism(outer, BASE + DEPTH + 1)) + rim


def exact_solid(height, mask=None, crop="plate"):
    """A full grid solid whose top is ``height`` (mm, > 0) itself, plus 0.001 mm."""
    top = float(np.max(height if mask is None else height[mask]))
    return build_solid(height, mask, width_mm=WIDTH * height.shape[1] / N, depth_mm=top,
                       base_mm=0.001, crop=crop)


def naive_sunken(z, mask):
    """The block minus a cutter whose bottom is the carving (a full grid solid turned over)."""
    import manifold3d as m3

    from nodes.mesh import map_heights

    top = BASE + DEPTH
    h, w = z.shape
    carving = map_heights(np.where(mask, z, 0.0), BASE, DEPTH)
    thick = np.where(mask, top - carving, 0.0) + 1.0  # from the carving to 1 mm above the top
    c = exact_solid(thick)
    cv = c.vertices.copy()
    cv[:, 2] = top + 1.0 - cv[:, 2]  # turned over: its bottom is the carving
    cutter = mf(Mesh(cv, c.faces[:, ::-1].copy()))
    return m3.Manifold.cube([WIDTH, h * WIDTH / w, top]) - cutter


def naive_mask_margin(z, mask, margin=4.0):
    import cv2
    import manifold3d as m3

    h, w = z.shape
    s = WIDTH / w
    plate = mf(build_solid(np.pad(z, 64), np.pad(mask, 64), width_mm=WIDTH * (w + 128) / w,
                           depth_mm=DEPTH, base_mm=BASE))
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    polys = [np.stack([(c[:, 0, 0] + 64.5) * s, (h + 64 - c[:, 0, 1] - 0.5) * s], 1)
             for c in cs]
    outline = m3.CrossSection(polys).offset(margin + 0.5 * s, m3.JoinType.Round, 2, 180)
    return plate ^ prism(outline, BASE + DEPTH + 1)


def naive_cylinder(z_mm):
    import manifold3d as m3

    rod = mf(wrap_cylinder(z_mm, R_CYL, 360.0, 0.0))  # the full grid solid, filled to the axis
    h = z_mm.shape[0] * R_CYL * 2 * np.pi / z_mm.shape[1]
    return rod - m3.Manifold.cylinder(3 * h, R_CYL - WALL, R_CYL - WALL, 1024).translate(
        [0, 0, -h])


def naive_sphere(z_mm, angle=120.0):
    import manifold3d as m3

    cap = mf(wrap_sphere(z_mm, R_SPH, angle, 0.0))
    return cap - m3.Manifold.sphere(R_SPH - WALL, 1024)


def vase():
    import manifold3d as m3
    import trimesh

    prof = [(0, 0), (22, 0), (27, 6), (31, 22), (32, 40), (29, 60), (20, 80), (15, 90), (17, 97),
            (17, 100), (0, 100)]
    m = m3.CrossSection([prof]).revolve(256).to_mesh()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts))


def naive_mesh(z_mm, mask, target, width=50.0):
    """A stamp: the grid solid of the relief cut along its mask, reaching from the vase's axis
    plane out to the surface (taken as a cylinder of radius 31 mm) plus the relief, seen along
    +y (heights along the projection, not the normal), united with the vase."""
    import manifold3d as m3

    h, w = z_mm.shape
    s = width / w
    xs = (np.arange(w) + 0.5) * s - width / 2
    surf = np.sqrt(np.clip(31.0 ** 2 - xs ** 2, 0, None))
    stamp = build_solid(surf[None, :] + z_mm, mask, width_mm=width,
                        depth_mm=float((surf[None, :] + z_mm)[mask].max()), base_mm=0.001,
                        crop="mask")
    v = stamp.vertices
    # (x, y up, Z out) -> world (x, -Z, y): the picture faces -y, centred at z = 45
    world = np.stack([v[:, 0] - width / 2, -v[:, 2], v[:, 1] - h * s / 2 + 45.0], 1)
    obj = m3.Manifold(m3.Mesh64(np.require(target.vertices, np.float64, ["C", "W"]),
                                np.require(target.faces, np.uint64, ["C", "W"])))
    return obj + mf(Mesh(world, stamp.faces))


def timed(fn, repeat=3):
    best = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best.append(time.perf_counter() - t0)
    return float(np.median(best)), out


def closed(result):
    import manifold3d as m3

    mesh = as_mesh(result) if isinstance(result, m3.Manifold) else result
    check_solid(mesh)
    return mesh


def main():
    z, mask = field(N)
    z_mm = relief_depths(z, mask, DEPTH)
    small_z, small_m = field(64)
    relief_mesh(small_z, small_m, width_mm=WIDTH, plate="ellipse", simplify_mm=0.1)  # compile
    target = vase()

    def ours(**form):
        return lambda: relief_mesh(z, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE,
                                   **form)

    forms = [
        ("plate: ellipse", ours(plate="ellipse"), lambda: naive_ellipse(z, mask)),
        ("plate: rounded, rim_mm 4",
         ours(plate="rounded", corner_mm=10, rim_mm=4, rim_height_mm=DEPTH),
         lambda: naive_rounded_rim(z, mask)),
        ("style: sunken", ours(style="sunken"), lambda: naive_sunken(z, mask)),
        ("crop: mask, margin_mm 4", ours(crop="mask", margin_mm=4),
         lambda: naive_mask_margin(z, mask)),
        ("wrap: cylinder 360, wall 3",
         lambda: wrap_cylinder(z_mm, R_CYL, 360.0, WALL), lambda: naive_cylinder(z_mm)),
        ("wrap: sphere cap 120, wall 3",
         lambda: wrap_sphere(z_mm, R_SPH, 120.0, WALL), lambda: naive_sphere(z_mm)),
        ("wrap: mesh (vase, 256 segments)",
         lambda: wrap_mesh(z_mm, mask, target, [0, 1, 0], [0, 0, 45], 50.0, 1.5),
         lambda: naive_mesh(z_mm, mask, target)),
        ("wrap: mesh, simplify_mm 0.01",
         lambda: wrap_mesh(z_mm, mask, target, [0, 1, 0], [0, 0, 45], 50.0, 1.5, 0.01),
         lambda: naive_mesh(z_mm, mask, target)),
    ]
    rows = []
    for name, ours, naive in forms:
        # ours and the naive route alternately, three times each (the medians are compared:
        # one run of the naive route swung from 0.62 to 0.94 s between runs of this script)
        t_os, t_ns = [], []
        for _ in range(3):
            t, m_o = timed(ours, repeat=1)
            t_os.append(t)
            t, m_n = timed(naive, repeat=1)
            t_ns.append(t)
        t_o, t_n = float(np.median(t_os)), float(np.median(t_ns))
        closed(m_o)
        closed(m_n)
        rows.append([name, round(t_o, 2), len(m_o.faces), round(t_n, 2), round(t_o / t_n, 3),
                     "yes" if t_o <= 0.5 * t_n else "no"])
        print(rows[-1], flush=True)

    z2, mask2 = field(2 * N)
    z2_mm = relief_depths(z2, mask2, DEPTH)
    mem_forms = [
        ("plate (plain, for comparison)",
         lambda: build_solid(z2, mask2, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE)),
        ("plate: ellipse", lambda: relief_mesh(z2, mask2, width_mm=WIDTH, plate="ellipse")),
        ("plate: rounded, rim_mm 4",
         lambda: relief_mesh(z2, mask2, width_mm=WIDTH, plate="rounded", rim_mm=4)),
        ("style: sunken", lambda: relief_mesh(z2, mask2, width_mm=WIDTH, style="sunken")),
        ("crop: mask, margin_mm 4",
         lambda: relief_mesh(z2, mask2, width_mm=WIDTH, crop="mask", margin_mm=4)),
        ("wrap: cylinder 360, wall 3", lambda: wrap_cylinder(z2_mm, R_CYL, 360.0, WALL)),
        ("wrap: sphere cap 120, wall 3", lambda: wrap_sphere(z2_mm, R_SPH, 120.0, WALL)),
        ("wrap: mesh (vase)",
         lambda: wrap_mesh(z2_mm, mask2, target, [0, 1, 0], [0, 0, 45], 50.0, 1.5)),
    ]
    mrows = []
    for name, fn in mem_forms:
        peak = peak_python_memory(fn)
        mrows.append([name, round(peak / 2**20)])
        print(mrows[-1], flush=True)

    body = [f"Machine: {machine()}.", "",
            f"{N} x {N} relief (a dome with ripples on a disc mask), {WIDTH:g} mm wide, depth "
            f"{DEPTH:g}, base {BASE:g}; ours and the naive route run alternately, 3 times each, "
            "in the same process (medians). Every result checked closed with manifold3d. Goal: ours <= 0.5x "
            "the naive route.", "",
            table(["form", "ours (s)", "triangles", "naive (s)", "ratio", "<= 0.5x"], rows), "",
            f"Peak memory of ours at {2 * N} x {2 * N} (tracemalloc: Python and numpy "
            "allocations; manifold3d's C++ memory is not counted):", "",
            table(["form", "peak MiB"], mrows)]
    write_section("forms", "forms: shaped, sunken and wrapped solids", "\n".join(body))


if __name__ == "__main__":
    main()
