"""Benchmark: carving at 1024 x 1024, 0.1 mm a pixel.

1. The closing (what a tool cuts at zero stepover, :func:`nodes.carve.morphology.closing`)
   against ``scipy.ndimage.grey_closing`` with the same non-flat structuring element (the tool's
   profile, negated, on its disc), timed in the same run on the same float32 surface; equal
   results checked against scipy's two passes with the tool kept over the picture (cval -inf
   for the dilation, +inf for the erosion) and against grey_closing itself away from the border.
   Goal: <= 0.25x.
2. The carve node as a recipe runs it (the closing, what is left, the table with the
   smallest-ball search).
3. The toolpath's drop-cutter against OpenCAMLib's BatchDropCutter for the same points (a
   finishing raster's samples) on the same relief (the mesh node's solid written as STL by the
   project's writer). OpenCAMLib runs on two random samples of the points; its time is the line
   through the two, at the whole count. Goal: <= 0.02x.
4. The toolpath node as a recipe runs it (3.175 mm ball, stepover 0.3 mm: the finishing raster,
   its G-code, the replayed cut, the table and the preview) against OpenCAMLib's
   BatchDropCutter for the same points on the same STL: the node's time against OpenCAMLib's
   for the raster's samples (the points the node drops the tool at, before refining), taken on
   two random samples of the program's own points and scaled; OpenCAMLib's heights checked
   against the program's there. Goal: <= 0.02x.
5. A whole finishing program (drop-cutter, refinement, merging, clearance, the replayed cut).

Surfaces: the ``scene`` sample through gradient and solve (1024 x 770, set on a 1024 x 1024
plate, mask outside) and a rough random one (Gaussian noise blurred by 3 px, 1 mm deep), the
worst case for the closing's skipping.

    .venv/bin/python bench/bench_carve.py
"""

from __future__ import annotations

import math
import pathlib
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import machine, table, timeit, write_section  # noqa: E402

from nodes.carve import (Tool, closing, drop_cutter, gcode, program, raster,  # noqa: E402
                         relief_surface, structure, target_mm)

N = 1024
WIDTH, DEPTH, BASE = 102.4, 5.0, 2.0  # 0.1 mm a pixel


def scene_relief():
    """The scene sample's relief (sample -> gradient -> solve), on a 1024 x 1024 plate."""
    from graph.registry import default_registry

    reg = default_registry()
    s = reg.get("sample").call(name="scene", size=N)
    g = reg.get("gradient").call(normals=s["normals"], alpha=1.0)
    h = reg.get("solve").call(gradient=g, mask=s["mask"], lambda_=0.02, boundary="zero")
    pad = N - h.shape[0]
    top, bottom = pad // 2, pad - pad // 2
    return (np.pad(h, ((top, bottom), (0, 0))), np.pad(s["mask"], ((top, bottom), (0, 0))))


def rough_relief():
    from scipy import ndimage

    z = ndimage.gaussian_filter(np.random.default_rng(0).normal(size=(N, N)), 3)
    return (z / np.ptp(z)).astype(np.float32), None


def scipy_pair(t, fp, st):
    from scipy import ndimage

    tips = ndimage.grey_dilation(t, footprint=fp, structure=st, mode="constant", cval=-np.inf)
    return ndimage.grey_erosion(tips, footprint=fp, structure=st, mode="constant", cval=np.inf)


def closing_rows(surfaces):
    from scipy import ndimage

    rows = []
    for name, (t, _) in surfaces.items():
        tools = ([Tool("ball", 3.175), Tool("flat", 3.175), Tool("vbit", 3.175, 60.0)]
                 if name == "scene" else [Tool("ball", 3.175)])
        for tool in tools:
            fp, st = structure(tool, WIDTH / N)
            ours = timeit(lambda: closing(t, WIDTH / N, tool), repeat=3, warmup=1)
            base = timeit(lambda: ndimage.grey_closing(t, footprint=fp, structure=st),
                          repeat=1, warmup=0)
            cut = closing(t, WIDTH / N, tool)
            ref = np.maximum(scipy_pair(t, fp, st), t)
            plain = np.maximum(ndimage.grey_closing(t, footprint=fp, structure=st), t)
            p = fp.shape[0] // 2
            inner = (slice(2 * p, -2 * p),) * 2
            ulp = float(np.spacing(np.float32(np.abs(t).max())))
            rows.append([name, f"{tool.kind} {tool.diameter_mm:g} mm", f"{fp.sum()}",
                         f"{ours:.3f}", f"{base:.3f}", f"{ours / base:.3f}x",
                         f"{np.abs(cut - ref).max() / ulp:.2f}",
                         f"{np.abs(cut[inner] - plain[inner]).max() / ulp:.2f}"])
            print(rows[-1], flush=True)
    return rows


def node_rows(height, mask):
    from graph.registry import default_registry

    spec = default_registry().get("carve")
    rows = []
    for tool in ("ball", "flat", "vbit"):
        out = {}

        def run():
            out.update(spec.call(height=height, mask=mask, width_mm=WIDTH, tool=tool))

        secs = timeit(run, repeat=3, warmup=1)
        (mx, mean, pct, smallest), = out["table"].rows
        rows.append([tool, f"{secs:.3f}", f"{mx:.4f}", f"{mean:.5f}", f"{pct:.2f}",
                     f"{smallest:.3f}"])
        print(rows[-1], flush=True)
    return rows


def ocl_batch(stl, cutter, xy):
    import opencamlib as ocl

    surface = ocl.STLSurf()
    ocl.STLReader(str(stl), surface)
    batch = ocl.BatchDropCutter()
    batch.setSTL(surface)
    batch.setCutter(cutter)  # the batch keeps a raw pointer: ``cutter`` stays referenced
    for x, y in xy:
        batch.appendPoint(ocl.CLPoint(float(x), float(y), -100.0))
    t0 = time.perf_counter()
    batch.run()
    secs = time.perf_counter() - t0
    return np.array([p.z for p in batch.getCLPoints()]), secs


def drop_rows(height, mask, folder):
    import opencamlib as ocl

    from graph.registry import default_registry
    from nodes.mesh import relief_mesh

    target, _, spacing = target_mm(height, mask, WIDTH, DEPTH, BASE)
    surface = relief_surface(target, spacing)
    stl = pathlib.Path(folder) / "relief.stl"
    solid = relief_mesh(height, mask, width_mm=WIDTH, depth_mm=DEPTH, base_mm=BASE)
    default_registry().writer_for("mesh", "stl").func(str(stl), solid, {})
    xy = np.concatenate(raster(surface.width_mm, surface.height_mm, "x", 0.5, spacing))
    rng = np.random.default_rng(1)
    small, large = 60, 240
    pick = rng.choice(len(xy), small + large, replace=False)
    rows = []
    for tool, cutter in ((Tool("ball", 3.175), ocl.BallCutter(3.175, 30.0)),
                         (Tool("flat", 3.175), ocl.CylCutter(3.175, 30.0)),
                         (Tool("vbit", 3.175, 60.0), ocl.ConeCutter(3.175, math.radians(30),
                                                                    30.0))):
        drop_cutter(surface, tool, xy[:4, 0], xy[:4, 1])
        ours = timeit(lambda: drop_cutter(surface, tool, xy[:, 0], xy[:, 1]), repeat=3,
                      warmup=0)
        z1, t1 = ocl_batch(stl, cutter, xy[pick[:small]])
        z2, t2 = ocl_batch(stl, cutter, xy[pick[small:]])
        per = max((t2 - t1) / (large - small), 0.0)
        fixed = max(t1 - per * small, 0.0)
        theirs = fixed + per * len(xy)
        mine = drop_cutter(surface, tool, xy[pick, 0], xy[pick, 1])
        diff = mine - np.concatenate([z1, z2])
        rows.append([tool.kind, f"{len(xy)}", f"{ours:.3f}", f"{ours / len(xy) * 1e6:.2f}",
                     f"{per * 1e6:.0f}", f"{fixed:.2f}", f"{theirs:.0f}",
                     f"{ours / theirs:.5f}x", f"{np.abs(diff).max():.2e}",
                     f"{max(-diff.min(), 0.0):.2e}"])
        print(rows[-1], flush=True)
    return rows


def program_points(text: str, top: float, safe: float):
    """The points the G1 moves of a program reach below the safe height, in the mesh node's
    frame (X, Y, Z + ``top``), read back from its text."""
    pos = {"X": None, "Y": None, "Z": None}
    out = []
    for line in text.splitlines():
        words = line.split()
        if words[0] not in ("G0", "G1"):
            continue
        for w in words[1:]:
            if w[0] in pos:
                pos[w[0]] = float(w[1:])
        if words[0] == "G1" and pos["Z"] < safe and pos["X"] is not None:
            out.append((pos["X"], pos["Y"], pos["Z"] + top))
    return np.array(out)


def toolpath_rows(height, mask, folder):
    """The toolpath node against OpenCAMLib (module docstring, 4)."""
    import opencamlib as ocl

    from graph.registry import default_registry

    spec = default_registry().get("toolpath")
    target, _, spacing = target_mm(height, mask, WIDTH, DEPTH, BASE)
    surface = relief_surface(target, spacing)
    stl = pathlib.Path(folder) / "relief.stl"  # drop_rows wrote it
    out = {}

    def run():
        out.update(spec.call(height=height, mask=mask, width_mm=WIDTH, depth_mm=DEPTH,
                             base_mm=BASE, tool="ball", tool_mm=3.175, stepover_mm=0.3))

    secs = timeit(run, repeat=1, warmup=1)
    samples = len(np.concatenate(raster(surface.width_mm, surface.height_mm, "x", 0.3,
                                        spacing)))
    pts = program_points(out["gcode"], BASE + DEPTH, 5.0)
    rng = np.random.default_rng(2)
    small, large = 60, 240
    pick = pts[rng.choice(len(pts), small + large, replace=False)]
    cutter = ocl.BallCutter(3.175, 30.0)  # held here: the batch keeps a raw pointer to it
    z1, t1 = ocl_batch(stl, cutter, pick[:small, :2])
    z2, t2 = ocl_batch(stl, cutter, pick[small:, :2])
    per = max((t2 - t1) / (large - small), 0.0)
    fixed = max(t1 - per * small, 0.0)
    theirs = fixed + per * samples
    diff = np.abs(pick[:, 2] - np.concatenate([z1, z2]))
    (path_mm, _, minutes, passes, _, scallop, _), = out["table"].rows
    row = ["ball 3.175 mm, x, stepover 0.3 mm", f"{secs:.2f}", f"{samples}", f"{len(pts)}",
           f"{len(out['gcode'].splitlines())}", f"{per * 1e6:.0f}", f"{theirs:.0f}",
           f"{secs / theirs:.5f}x", f"{diff.max():.2e}", f"{passes}", f"{minutes:.1f}",
           f"{scallop:.3f}"]
    print(row, flush=True)
    return [row]


def program_rows(height, mask):
    target, fg, spacing = target_mm(height, mask, WIDTH, DEPTH, BASE)
    rows = []
    for tool, direction, rough in ((Tool("ball", 3.175), "x", 0.0),
                                   (Tool("ball", 3.175), "both", 6.0)):
        out = {}

        def run():
            out["p"] = program(target, spacing, tool, stepover_mm=0.5, direction=direction,
                               fg=fg, rough_tool_mm=rough, stepdown_mm=1.5, allowance_mm=0.3)

        secs = timeit(run, repeat=1, warmup=1)
        prog = out["p"]
        lines = sum(len(gcode(p).splitlines()) for p in prog.paths)
        s = prog.summary
        rows.append([f"{tool.kind} {tool.diameter_mm:g} mm, {direction}"
                     + (f", roughing {rough:g} mm flat" if rough else ""), f"{secs:.2f}",
                     f"{lines}", f"{s['path_mm']:.0f}", f"{s['minutes']:.1f}", f"{s['passes']}",
                     f"{s['max_scallop_mm']:.3f}", f"{s['max_gouge_mm']:.1e}"])
        print(rows[-1], flush=True)
    return rows


def main():
    t_start = time.perf_counter()
    scene = scene_relief()
    target, _, _ = target_mm(*scene, WIDTH, DEPTH, BASE)
    rough, _ = rough_relief()
    surfaces = {"scene": (target.astype(np.float32), None),
                "rough": ((2.0 + rough).astype(np.float32), None)}
    lines = [f"Machine: {machine()} (shared with other jobs: timings are noisy; each ratio is "
             "taken in the same run).", "",
             f"{N} x {N} at 0.1 mm a pixel (width_mm {WIDTH:g}, depth_mm {DEPTH:g}, base_mm "
             f"{BASE:g}). scene: the scene sample's relief on the plate; rough: Gaussian noise "
             "blurred by 3 px, 1 mm deep.", ""]
    rows = closing_rows(surfaces)
    lines += ["### The closing against scipy.ndimage.grey_closing", "",
              table(["surface", "tool", "disc offsets", "ours s", "grey_closing s", "ratio",
                     "max diff, ulps (tool over the picture)",
                     "max diff, ulps (grey_closing, interior)"], rows), "",
              "Ours: median of 3 after a warm-up; scipy once. Differences in float32 ulps of "
              "the surface's largest height (scipy adds in float64 and rounds each pass). "
              "Goal: ratio <= 0.25x.", ""]
    rows = node_rows(*scene)
    lines += ["### The carve node (cut, left, the table and its smallest-ball search)", "",
              table(["tool", "seconds", "max_left_mm", "mean_left_mm", "area_left_pct",
                     "smallest_tool_mm"], rows), "", "scene relief, tool_mm 3.175, "
              "tolerance_mm 0.05; median of 3.", ""]
    with tempfile.TemporaryDirectory() as folder:
        rows = drop_rows(*scene, folder)
        tool_rows = toolpath_rows(*scene, folder)
    lines += ["### Drop-cutter against OpenCAMLib BatchDropCutter", "",
              table(["tool", "points", "ours s", "ours us/point", "OpenCAMLib us/point",
                     "OpenCAMLib fixed s", "OpenCAMLib s (scaled)", "ratio",
                     "max |ours - OpenCAMLib| mm", "OpenCAMLib above ours, mm"], rows), "",
              "Points: the samples of a finishing raster along x at stepover 0.5 mm on the "
              "scene relief; the same relief as the mesh node's STL for OpenCAMLib (2.1 M "
              "triangles). OpenCAMLib's time: two random samples (60 and 240 points), the "
              "line through them taken at the whole count; the differences are over those "
              "300 points. OpenCAMLib's ConeCutter misses cone contacts with triangle edges, "
              "so its V-bit heights are lower where those decide (never higher). Goal: ratio "
              "<= 0.02x.", ""]
    lines += ["### The toolpath node against OpenCAMLib BatchDropCutter", "",
              table(["program", "node s", "raster samples", "program points", "G-code lines",
                     "OpenCAMLib us/point", "OpenCAMLib s (scaled to the samples)", "ratio",
                     "max |program - OpenCAMLib| mm", "passes", "minutes at the feeds",
                     "max scallop mm"], tool_rows), "",
              "The node as a recipe runs it (scene relief, 1024 x 1024 at 0.1 mm a pixel, "
              "3.175 mm ball, stepover 0.3 mm along x: the drop-cutter raster, refinement, "
              "merging, clearance, the G-code, the replayed cut, the table and the preview), "
              "once after a warm-up. OpenCAMLib: BallCutter on the same STL, timed on two "
              "random samples (60 and 240) of the program's points, the line through them "
              "taken at the raster's samples (the points the node drops the tool at before "
              "refining; a CAM program needs at least those); the heights compared there. "
              "Goal: ratio <= 0.02x.", ""]
    rows = program_rows(*scene)
    lines += ["### Whole programs (scene relief, stepover 0.5 mm)", "",
              table(["program", "seconds", "G-code lines", "path mm", "minutes at the feeds",
                     "passes", "max scallop mm", "max gouge mm"], rows), "",
              f"Whole benchmark: {time.perf_counter() - t_start:.0f} s."]
    write_section("carve", "Carving: the tool's closing, drop-cutter and toolpaths",
                  "\n".join(lines))


if __name__ == "__main__":
    main()
