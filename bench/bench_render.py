"""render_mesh: time against face count and picture size, mesh loading timed apart.

Baseline (same run, same mesh, same size): a plain numpy rasteriser that loops over the
triangles in Python and fills each one's bounding box with vectorised edge tests and a depth
test, the straightforward way to write it without a compiled kernel.
"""

from __future__ import annotations

import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import SHARED_DATA, table, timeit, write_section  # noqa: E402

from nodes.mesh_io import load_mesh  # noqa: E402
from nodes.render_mesh import render_mesh, view_rotation, weld  # noqa: E402
from nodes.samples import build_sample  # noqa: E402

MESHES = ["teapot", "hand_closed", "armadillo", "lionstatue", "stanford-bunny"]
GOAL_S = 3.0


def numpy_rasterise(vertices, faces, size, margin=0.05):
    """Baseline z-buffer: Python loop over triangles, numpy inside each bounding box."""
    pv, fc = weld(vertices @ view_rotation().T, faces)
    lo, hi = pv.min(axis=0), pv.max(axis=0)
    w, h = hi[0] - lo[0], hi[1] - lo[1]
    pad = margin * max(w, h)
    s = size / (w + 2 * pad)
    rows = max(1, int(round((h + 2 * pad) * s)))
    u = (pv[:, 0] - lo[0] + pad) * s
    v = (0.5 * (lo[1] + hi[1]) + rows / (2 * s) - pv[:, 1]) * s
    d = pv[:, 2] * s
    zbuf = np.full((rows, size), -np.inf)
    fid = np.full((rows, size), -1, dtype=np.int64)
    for f, (a, b, c) in enumerate(fc):
        area = (u[b] - u[a]) * (v[c] - v[a]) - (u[c] - u[a]) * (v[b] - v[a])
        if abs(area) < 1e-12:
            continue
        j0 = max(int(np.ceil(min(u[a], u[b], u[c]) - 0.5)), 0)
        j1 = min(int(np.floor(max(u[a], u[b], u[c]) - 0.5)), size - 1)
        i0 = max(int(np.ceil(min(v[a], v[b], v[c]) - 0.5)), 0)
        i1 = min(int(np.floor(max(v[a], v[b], v[c]) - 0.5)), rows - 1)
        if j1 < j0 or i1 < i0:
            continue
        px, py = np.meshgrid(np.arange(j0, j1 + 1) + 0.5, np.arange(i0, i1 + 1) + 0.5)
        w0 = ((u[b] - px) * (v[c] - py) - (u[c] - px) * (v[b] - py)) / area
        w1 = ((u[c] - px) * (v[a] - py) - (u[a] - px) * (v[c] - py)) / area
        w2 = 1 - w0 - w1
        z = w0 * d[a] + w1 * d[b] + w2 * d[c]
        box = zbuf[i0:i1 + 1, j0:j1 + 1]
        take = (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9) & (z > box)
        box[take] = z[take]
        fid[i0:i1 + 1, j0:j1 + 1][take] = f
    return fid >= 0


def main() -> int:
    if not (SHARED_DATA / "meshes").is_dir():
        print("../shared/data/meshes is absent", file=sys.stderr)
        return 1
    meshes = {}
    load_rows = []
    for name in MESHES:
        path = SHARED_DATA / "meshes" / f"{name}.obj"
        t_load = timeit(lambda: load_mesh(path), repeat=3)
        meshes[name] = load_mesh(path)
        load_rows.append([name, len(meshes[name][1]), t_load])
    t0 = time.perf_counter()
    golf = build_sample("golf")
    load_rows.append(["golf (sample, built)", len(golf.faces), time.perf_counter() - t0])
    meshes["golf (sample)"] = (golf.vertices, golf.faces)
    import trimesh

    fine = trimesh.Trimesh(*meshes["lionstatue"], process=False).subdivide()
    meshes["lionstatue subdivided"] = (np.asarray(fine.vertices), np.asarray(fine.faces))

    # First call in this process (numba's on-disk cache normally holds the compiled kernels).
    t0 = time.perf_counter()
    render_mesh(*meshes["teapot"], size=64)
    first_call = time.perf_counter() - t0

    lion = meshes["lionstatue"]
    size_rows = []
    for size in (256, 512, 1024, 2048):
        t_s = timeit(lambda: render_mesh(*lion, size=size), repeat=3)
        t_f = timeit(lambda: render_mesh(*lion, size=size, smooth=False), repeat=3)
        rows = render_mesh(*lion, size=size, smooth=False).mask.shape[0]
        size_rows.append([size, f"{size} x {rows}", t_s, t_f])

    face_rows = []
    for name, (v, f) in sorted(meshes.items(), key=lambda kv: len(kv[1][1])):
        t_r = timeit(lambda: render_mesh(v, f, size=1024), repeat=3)
        face_rows.append([name, len(f), t_r, 1e9 * t_r / len(f)])

    # Baseline on the lion at 256 px, same run.
    base_size = 256
    t_ours = timeit(lambda: render_mesh(*lion, size=base_size), repeat=3)
    t0 = time.perf_counter()
    base_mask = numpy_rasterise(*lion, size=base_size)
    t_base = time.perf_counter() - t0
    agree = float((base_mask == render_mesh(*lion, size=base_size).mask).mean())

    t_load_lion = next(r[2] for r in load_rows if r[0] == "lionstatue")
    t_lion_1024 = next(r[2] for r in size_rows if r[0] == 1024)
    total = t_load_lion + t_lion_1024
    body = [
        "Orthographic z-buffer rendering (numba) of normals, height and mask; times are medians "
        "of 3 runs. Render = everything after the mesh is in memory (weld, rasterise, winding "
        "repair, smooth normals, shading).",
        "",
        f"**Goal**: lion statue (63k faces) at 1024 px in <= {GOAL_S:g} s: load "
        f"{t_load_lion:.3f} s + render {t_lion_1024:.3f} s = **{total:.3f} s** "
        f"({'met' if total <= GOAL_S else 'NOT met'}).",
        "",
        f"**Baseline** (Python loop over triangles, numpy per bounding box) on the lion at "
        f"{base_size} px: {t_base:.2f} s vs ours {t_ours:.3f} s: **{t_base / t_ours:.0f}x** "
        f"faster (masks agree on {100 * agree:.2f} % of pixels).",
        "",
        f"First call in a fresh process (teapot, 64 px, compiled kernels from numba's cache): "
        f"{first_call:.2f} s.",
        "",
        "Loading (trimesh OBJ reader; the golf sample is built with manifold3d):",
        "",
        table(["mesh", "faces", "load s"], load_rows),
        "",
        "Lion statue against picture size:",
        "",
        table(["width px", "picture", "smooth s", "flat s"], size_rows),
        "",
        "Against face count at 1024 px (smooth normals):",
        "",
        table(["mesh", "faces", "render s", "ns per face (pixels included)"], face_rows),
    ]
    write_section("render", "render_mesh: rendering 3D models", "\n".join(body))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
