"""Scaling: every node at 256^2 .. 2048^2 (time and peak memory) with the fitted exponent of
time against pixel count, so that nothing hides an O(N^2); 4096^2 for the solve and the
bilateral split."""

from __future__ import annotations

import gc
import math
import pathlib
import shutil
import sys
import tempfile
import time
import tracemalloc

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import SHARED_DATA, table, write_section  # noqa: E402
from graph.context import Context  # noqa: E402
from graph.execute import run_step  # noqa: E402
from graph.plan import Step  # noqa: E402
from graph.registry import default_registry  # noqa: E402
from graph.types import ANY, TYPES, freeze  # noqa: E402

SIZES = (256, 512, 1024, 2048)
BIG = {"bilateral_split": 4096, "solve": 4096}


def surface(n):
    """A dome with ripples on a disc-and-bar mask: height, normals, mask, image, gradient."""
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float64)
    x, y = xx - n / 2, n / 2 - yy
    r = 0.38 * n
    mask = (x * x + y * y < r * r) | ((np.abs(y) < 0.08 * n) & (np.abs(x) < 0.47 * n))
    z = np.sqrt(np.clip(r * r - x * x - y * y, 0, None)) * 0.5
    z += 0.01 * n * np.sin(xx * 40 / n) * np.cos(yy * 30 / n)
    z = np.where(mask, z, 0)
    gy_row, gx = np.gradient(z)
    gy = -gy_row
    nrm = np.stack([-gx, -gy, np.ones_like(z)], -1)
    nrm /= np.linalg.norm(nrm, axis=2, keepdims=True)
    nrm[~mask] = 0
    img = (z - z.min()) / (np.ptp(z) or 1)
    return {
        "height": z.astype(np.float32), "normals": nrm.astype(np.float32), "mask": mask,
        "image": np.repeat(img[:, :, None], 3, axis=2).astype(np.float32),
        "gradient": np.stack([gx, gy], -1).astype(np.float32),
        "labels": (img * 2.99).astype(np.int32),
    }


# node type -> (inputs by port -> name in surface(), params)
CASES = {
    "bilateral_split": ({"normals": "normals"}, {"sigma_c": 3.0}),
    "subtract": ({"a": "normals", "b": "normals"}, {}),
    "compose": ({"detail": "normals", "base": "normals"}, {}),
    "tune_detail": ({"detail": "normals"}, {"beta": 1.0, "gamma": 0.5}),
    "transfer_patch": ({"base": "normals", "detail": "normals"}, {}),
    "edit_region": ({"normals": "normals", "mask": "mask"}, {"op": "smooth"}),
    "select": ({"a": "normals", "b": "normals", "mask": "mask"}, {"feather": 4.0}),
    "height_to_normals": ({"height": "height", "mask": "mask"}, {}),
    "image_to_normals": ({"image": "image"}, {}),
    "sketch": ({"image": "image"}, {}),
    "sketch_to_base": ({"sketch": "sketch"}, {"iterations": 500}),
    "gradient": ({"normals": "normals"}, {"alpha": 1.0}),
    "h_function": ({"like": "normals"}, {"kind": "dome"}),
    "solve": ({"gradient": "gradient", "mask": "mask"}, {"lambda": 0.05}),
    "mesh": ({"height": "height", "mask": "mask"}, {}),
    "shade": ({"height": "height"}, {}),
    "render_mesh": ({}, {"path": str(SHARED_DATA / "meshes" / "lionstatue.obj")}),
    "sample": ({}, {"name": "golf"}),
    "sample_image": ({}, {"name": "portrait"}),
    "quantize": ({"height": "height", "mask": "mask"}, {"count": 3}),
    # loaders read a file of the size written just before with the project's own writers
    "load_normals": ({}, {"file": ("normals", "png")}),
    "load_image": ({}, {"file": ("image", "png")}),
    "load_mask": ({}, {"file": ("mask", "png")}),
    "load_labels": ({}, {"file": ("labels", "png")}),
    "load_height": ({}, {"file": ("height", "exr")}),
}


def measure(spec, inputs, params):
    step = Step(spec.type, spec, params, {})
    ctx = Context(quiet=True)
    gc.collect()
    tracemalloc.start()
    t0 = time.perf_counter()
    run_step(step, inputs, ctx)
    secs = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return secs, peak


def fit_exponent(sizes, times):
    pts = [(math.log(s * s), math.log(t)) for s, t in zip(sizes, times) if t > 0 and s >= 512]
    if len(pts) < 2:
        return float("nan")
    xs, ys = zip(*pts)
    return float(np.polyfit(xs, ys, 1)[0])


def main():
    reg = default_registry()
    tmp = tempfile.mkdtemp(prefix="relief-scaling-")
    rows, skipped = [], []
    data_cache = {}
    for ntype, (ins, extra) in CASES.items():
        if ntype not in reg.specs:
            skipped.append(f"{ntype}: not declared")
            continue
        spec = reg.get(ntype)
        if ntype == "render_mesh" and not pathlib.Path(extra["path"]).is_file():
            skipped.append("render_mesh: ../shared/data is absent")
            continue
        sizes = list(SIZES) + ([BIG[ntype]] if ntype in BIG else [])
        times, peaks = [], []
        for n in sizes:
            if n not in data_cache:  # the inputs of each size are built once (4096^2 each time)
                data_cache[n] = surface(n)
            d = data_cache[n] if n in SIZES else data_cache.pop(n)
            if "sketch" not in d:
                d["sketch"] = reg.get("sketch").call(image=d["image"])
            params = {p.name: p.default for p in spec.params}
            params.update({k: v for k, v in extra.items() if k != "file"})
            if ntype in ("render_mesh", "sample", "sample_image"):
                params["size"] = n
            if "file" in extra:
                kind, ext = extra["file"]
                path = pathlib.Path(tmp) / f"{kind}-{n}.{ext}"
                if not path.exists():
                    reg.writer_for(kind, ext).func(str(path), d[kind], {})
                params["path"] = str(path)
            inputs = {}
            for port, name in ins.items():
                decl = spec.input(port)
                value = np.array(d[name])
                if decl.type != ANY:
                    value = TYPES[decl.type].coerce(value)
                inputs[port] = freeze(value)
            # warm numba caches once at the smallest size
            if n == sizes[0]:
                measure(spec, inputs, params)
            secs, peak = measure(spec, inputs, params)
            times.append(secs)
            peaks.append(peak)
            print(f"{ntype} {n}: {secs:.3f} s, {peak / 2**20:.0f} MiB", flush=True)
        k = fit_exponent(sizes, times)
        row = [ntype] + [f"{t:.3f} s / {p / 2**20:.0f} MiB" for t, p in zip(times, peaks)]
        row += ["" for _ in range(len(SIZES) + 1 - len(times))]
        row.append(f"{k:.2f}")
        rows.append(row)
    shutil.rmtree(tmp, ignore_errors=True)
    header = ["node"] + [f"{s}^2" for s in SIZES] + ["4096^2", "exponent"]
    body = ("Time of one call (after a warm-up at 256^2 for compiled kernels) and peak memory "
            "allocated through Python's allocator (numpy arrays included; buffers allocated "
            "inside numba kernels are not seen by tracemalloc). The exponent is the slope of "
            "log time against log pixel count from 512^2 up: 1.0 is linear in the pixels.\n\n"
            "render_mesh renders lionstatue.obj (and sample the golf ball) at the given width: "
            "their time is mostly the fixed cost of the model's 63k (80k) faces, so their "
            "exponent is not a pixel scaling; sketch_to_base runs 500 iterations on its default "
            "128 px grid. Loaders read a file of that size written by the project's writers "
            "(16-bit PNG normals, 8-bit PNG image/mask/labels, EXR height).\n\n" + table(header, rows))
    if skipped:
        body += "\n\nSkipped: " + "; ".join(skipped)
    write_section("scaling", "Scaling of every node, 256^2 to 2048^2 (4096^2 for solve and "
                  "bilateral)", body)


if __name__ == "__main__":
    main()
