"""Benchmark: the bilateral decomposition of normal images against OpenCV's bilateralFilter.

Input: a procedural 1024 x 1024 normal image with a silhouette (a five-lobed dome with ripples
and noise on a background of zero vectors), sigma_s = 0.9. ``bilateral_split`` (our filter plus
the (-) operator) is timed against ``cv2.bilateralFilter`` on the same float32 image in the same
run (OpenCV's filter is only a baseline: it uses an L1 colour distance, so it is not the filter
of docs/nodes.md; its deviation from the definition is reported too). Then: the maximum
deviation of our filter from a brute-force evaluation of the definition on a crop around the
silhouette, and the scaling from 256^2 to 2048^2.

Then what a user sees: the node time of ``bilateral_split`` in the run report of ``relief run``
(a fresh process and a fresh cache, so kernel loading, the (-) operator and the cache write are
counted), on that input and on a textured one (a disc covering 63% of the picture, heights
(0.2 - r^2) N + 3 sin(70 x) cos(55 y), x and y in [-1/2, 1/2]), against cv2.bilateralFilter timed
in this process right after each run. The median of three runs of each.

    .venv/bin/python bench/bench_bilateral.py
"""

from __future__ import annotations

import json
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import machine, table, timeit, write_section  # noqa: E402
from tests.nodes.test_bilateral import brute_force  # noqa: E402  (the tests' reference)

import cv2  # noqa: E402

from nodes.bilateral import (CHECK_DEG, SERIES_TOL_SMALL_WINDOW,  # noqa: E402
                             bilateral_filter, bilateral_split, degree_for, foreground,
                             series_degree, short_series_pays)
from nodes.blur import radius  # noqa: E402


def test_image(size: int, seed: int = 0) -> np.ndarray:
    """A dome with a wavy five-lobed outline, ripples and noise; zero background."""
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float64)
    c = size / 2
    x, y = cols - c, c - rows
    ang, rad = np.arctan2(y, x), np.hypot(x, y)
    outline = 0.37 * size * (1 + 0.15 * np.cos(5 * ang))
    inside = rad < outline
    s = size / 1024
    z = 0.3 * size * np.sqrt(np.clip(1 - (rad / outline) ** 2, 0, 1))
    z += 4 * s * np.sin(cols / (7 * s)) * np.cos(rows / (9 * s))
    z += np.random.default_rng(seed).normal(0, 0.3 * s, z.shape)
    gr, gc = np.gradient(z)
    n = np.dstack([-gc, gr, np.ones_like(z)])  # y up: dz/dy = -dz/drow
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    n[~inside] = 0
    return n.astype(np.float32)


def textured_image(size: int) -> np.ndarray:
    """A disc covering 63% of the picture, heights (0.2 - r^2) N + 3 sin(70 x) cos(55 y) in
    pixel units (N = size; x right and y up in [-1/2, 1/2]); zero background."""
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float64)
    x = (cols + 0.5) / size - 0.5
    y = 0.5 - (rows + 0.5) / size
    r2 = x * x + y * y
    z = (0.2 - r2) * size + 3 * np.sin(70 * x) * np.cos(55 * y)
    gr, gc = np.gradient(z)
    n = np.dstack([-gc, gr, np.ones_like(z)])
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    n[r2 >= 0.2] = 0
    return n.astype(np.float32)


def run_report_seconds(n: np.ndarray, sigma_c: float, folder: pathlib.Path, tag: str) -> float:
    """bilateral_split's node seconds in the report of ``relief run`` on ``n`` (fresh process,
    fresh cache)."""
    np.save(folder / f"{tag}.npy", n)
    recipe = folder / f"{tag}.yaml"
    recipe.write_text(f"version: 1\nname: {tag}\nnodes:\n"
                      f"  src: {{type: load_normals, params: {{path: {tag}.npy}}}}\n"
                      f"  split: {{type: bilateral_split, in: {{normals: src}}, "
                      f"params: {{sigma_c: {sigma_c}, sigma_s: 0.9}}}}\n"
                      f"outputs: {{base.npy: split.base, detail.npy: split.detail}}\n")
    cache = pathlib.Path(tempfile.mkdtemp(dir=folder))
    report = folder / f"{tag}.json"
    root = pathlib.Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, str(root / "cli.py"), "run", str(recipe), "--out",
                    str(folder / f"out_{tag}"), "--cache-dir", str(cache), "--report",
                    str(report), "-q"], check=True)
    return float(json.loads(report.read_text())["nodes"]["split"]["seconds"])


def max_angle_deg(a, b, fg):
    a, b = a.astype(np.float64), b.astype(np.float64)
    ang = np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))
    return float(np.degrees(ang[fg]).max())


def opencv(n, sigma_c):
    d = 2 * radius(sigma_c) + 1
    out = cv2.bilateralFilter(n, d, 0.9, sigma_c)
    length = np.linalg.norm(out, axis=2, keepdims=True)
    return np.where(length > 1e-6, out / np.maximum(length, 1e-6), 0)


def main():
    t_start = time.perf_counter()
    n = test_image(1024)
    fg = np.linalg.norm(n, axis=2) > 0.5
    lines = [f"Machine: {machine()} (shared with other jobs: timings are noisy; the ratio is "
             f"taken in the same run).", "",
             f"Input: 1024 x 1024 procedural normals with a silhouette ({fg.mean():.0%} "
             f"foreground), sigma_s = 0.9. K = series degree ((K+2)^2 separable blurs); pixels "
             f"whose error bound exceeds {CHECK_DEG:g} deg are recomputed exactly.", ""]

    rows = []
    for sc in (15.0, 12.0, 6.2, 3.0):  # 12 and 6.2: the studio's smooth edit and split
        d = 2 * radius(sc) + 1
        ours = timeit(lambda: bilateral_split(n, sc, 0.9), repeat=3, warmup=1)
        base = timeit(lambda: cv2.bilateralFilter(n, d, 0.9, sc), repeat=3,
                      warmup=0 if sc > 10 else 1)
        k, _, err = degree_for(0.9, sc)
        short = series_degree(0.9, SERIES_TOL_SMALL_WINDOW)
        if short[0] < k and short_series_pays(*foreground(n), sc, short, k):
            k, _, err = short  # what method auto picks for this picture
        rows.append([f"{sc:g}", f"{k} ({err:.1e})", f"{ours:.3f}",
                     f"cv2.bilateralFilter(d={d}, sigmaColor=0.9, sigmaSpace={sc:g})",
                     f"{base:.3f}", f"{ours / base:.3f}x"])
        print(rows[-1], flush=True)
    lines += ["### Time, 1024 x 1024", "",
              table(["sigma_c", "K (kernel error)", "bilateral_split s", "baseline", "baseline s",
                     "ratio"], rows),
              "", "Goal at sigma_c 15: ratio <= 0.25x. In one warm process (what the studio pays "
              "on a sigma_c change: 12 is edit_region's smooth edit in the demo recipe, 6.2 the "
              "studio benchmark's split).", ""]

    # accuracy against brute force on crops around the silhouette
    acc_rows = []
    edge = fg & ~np.roll(fg, 1, axis=1)
    ys, xs = np.nonzero(edge)
    for sc, size in ((3.0, 128), (15.0, 96)):
        i = len(ys) // 3
        y0 = int(np.clip(ys[i] - size // 2, 0, 1024 - size))
        x0 = int(np.clip(xs[i] - size // 2, 0, 1024 - size))
        crop = np.ascontiguousarray(n[y0:y0 + size, x0:x0 + size])
        cfg = fg[y0:y0 + size, x0:x0 + size]
        ref = brute_force(crop, sc, 0.9)
        ours = max_angle_deg(bilateral_filter(crop, sc, 0.9), ref, cfg)
        cvd = max_angle_deg(opencv(crop, sc), ref, cfg)
        acc_rows.append([f"{sc:g}", f"{size} x {size} at ({x0}, {y0})", f"{ours:.4f}",
                         f"{cvd:.2f}"])
        print(acc_rows[-1], flush=True)
    lines += ["### Maximum deviation from brute force (degrees, foreground incl. silhouette)", "",
              table(["sigma_c", "crop", "ours", "OpenCV"], acc_rows), ""]

    # what a user sees: node time in the run report (fresh process, fresh cache)
    rep_rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for tag, img in (("benchmark input", n), ("textured disc", textured_image(1024))):
            ours, base = [], []
            for k in range(3):
                ours.append(run_report_seconds(img, 15.0, pathlib.Path(tmp), f"in{k}"))
                t0 = time.perf_counter()
                cv2.bilateralFilter(img, 91, 0.9, 15.0)
                base.append(time.perf_counter() - t0)
            o, b = statistics.median(ours), statistics.median(base)
            fgi = np.linalg.norm(img, axis=2) > 0.5
            rep_rows.append([tag, f"{fgi.mean():.0%}", f"{o:.3f}", f"{b:.3f}", f"{o / b:.3f}x"])
            print(rep_rows[-1], flush=True)
    lines += ["### Node time in the run report, 1024 x 1024, sigma_c 15 (fresh process and cache)",
              "", table(["input", "foreground", "bilateral_split node s",
                         "cv2.bilateralFilter s", "ratio"], rep_rows), "",
              "Goal: ratio <= 0.25x on both.", ""]

    sc_rows = []
    for size in (256, 512, 1024, 2048):
        img = test_image(size)
        t = timeit(lambda: bilateral_split(img, 15.0, 0.9), repeat=1, warmup=0)
        sc_rows.append([f"{size}^2", f"{t:.3f}", f"{t / size ** 2 * 1e9:.0f}"])
        print(sc_rows[-1], flush=True)
    lines += ["### Scaling, sigma_c = 15", "",
              table(["size", "bilateral_split s", "ns / pixel"], sc_rows), "",
              f"Whole benchmark: {time.perf_counter() - t_start:.0f} s."]
    write_section("bilateral", "Bilateral decomposition of normal images", "\n".join(lines))


if __name__ == "__main__":
    main()
