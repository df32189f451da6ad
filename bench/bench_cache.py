"""The cache: cold run, warm rerun, a late change of the solve's lambda, and a verified entry
read against ``np.load`` of the same array, all at 1024 x 1024 and in one process."""

from __future__ import annotations

import pathlib
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import run_recipe, table, write_section  # noqa: E402
from graph.cache import DiskStore  # noqa: E402

SIZE = 1024

RECIPE = """
version: 1
name: cache-bench
nodes:
  src: {type: load_normals, params: {path: normals.png}}
  split: {type: bilateral_split, in: {normals: src}, params: {sigma_c: 4}}
  tune: {type: tune_detail, in: {detail: split.detail}, params: {beta: 1.0, gamma: 0.5}}
  merged: {type: compose, in: {detail: tune, base: split.base}}
  grad: {type: gradient, in: {normals: merged}, params: {alpha: 1.0}}
  relief: {type: solve, in: {gradient: grad, mask: src.mask}, params: {lambda: 0.1}}
  solid: {type: mesh, in: {height: relief, mask: src.mask}}
  look: {type: shade, in: {height: relief}}
outputs:
  relief.exr: relief
  relief.stl: solid
  preview.png: look
"""


def make_input(folder: pathlib.Path):
    from nodes.imageio import write_png

    yy, xx = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    x, y = xx - SIZE / 2, SIZE / 2 - yy
    r = 0.42 * SIZE
    z = np.sqrt(np.clip(r * r - x * x - y * y, 0, None)) + 6 * np.sin(xx / 9) * np.cos(yy / 13)
    mask = x * x + y * y < r * r
    gy, gx = np.gradient(z)
    n = np.stack([-gx, gy, np.ones_like(z)], -1)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    codes = np.rint((n + 1) / 2 * 65535).astype(np.uint16)
    codes[~mask] = 0
    write_png(folder / "normals.png", codes)
    (folder / "recipe.yaml").write_text(RECIPE)


def node_seconds(report, only=None):
    return sum(r["seconds"] for n, r in report["nodes"].items() if only is None or n in only)


def interleaved(fa, fb, repeat):
    """Median seconds of ``fa`` and ``fb`` timed alternately, so that a change in the load of
    a shared machine hits both alike."""
    fa(), fb()
    ta, tb = [], []
    for _ in range(repeat):
        for f, acc in ((fa, ta), (fb, tb)):
            t0 = time.perf_counter()
            f()
            acc.append(time.perf_counter() - t0)
    return statistics.median(ta), statistics.median(tb)


def main():
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        make_input(folder)
        colds, warms, lates, late_cold = [], [], [], []
        late_nodes = ("relief", "solid", "look")
        for i in range(3):
            store = DiskStore(folder / f"cache{i}")
            cold, cold_wall = run_recipe(folder, store)
            warm, warm_wall = run_recipe(folder, store)
            late, late_wall = run_recipe(folder, store, [f"relief.lambda={0.2 + 0.1 * i}"])
            assert {r["status"] for r in warm["nodes"].values()} == {"cached"}
            recomputed = sorted(n for n, r in late["nodes"].items() if r["status"] == "computed")
            assert recomputed == sorted(late_nodes), recomputed
            colds.append((node_seconds(cold), cold_wall))
            warms.append((node_seconds(warm), warm_wall))
            lates.append((node_seconds(late, late_nodes), late_wall))
            late_cold.append(node_seconds(cold, late_nodes))
        med = lambda xs, k: statistics.median(x[k] for x in xs)  # noqa: E731
        cold_n, cold_w = med(colds, 0), med(colds, 1)
        warm_n, warm_w = med(warms, 0), med(warms, 1)
        late_n, late_w = med(lates, 0), med(lates, 1)
        lc = statistics.median(late_cold)
        rows.append(["cold run (all computed)", cold_n, cold_w, "1.00", "baseline"])
        rows.append(["warm rerun (all cached)", warm_n, warm_w, f"{warm_n / cold_n:.3f}",
                     "<= 0.05 of cold"])
        rows.append(["late lambda change: solve, mesh, shade", late_n, late_w,
                     f"{late_n / lc:.2f} of their cold {lc:.3f} s", "<= 1.3x"])

        # a verified read of one 1024 x 1024 x 3 float32 entry against np.load of the same array
        arr = np.random.default_rng(0).random((SIZE, SIZE, 3), dtype=np.float32)
        store = DiskStore(folder / "readbench")
        store.put("ab" * 32, {"normals": "normals"}, {"normals": arr})
        np.save(folder / "plain.npy", arr)
        t_cache, t_np = interleaved(lambda: store.get("ab" * 32, {"normals": "normals"}),
                                    lambda: np.load(folder / "plain.npy"), repeat=31)
        read_rows = [["np.load", t_np * 1e3, "1.00"],
                     ["cache get (checksum verified, read-only)", t_cache * 1e3,
                      f"{t_cache / t_np:.2f}"]]
    body = (f"Recipe at {SIZE} x {SIZE} (load, bilateral split, tune, compose, gradient, solve, "
            "mesh, shade); medians of 3 cold/warm/late triples, each on a fresh cache.\n\n"
            + table(["run", "node seconds", "wall seconds", "ratio", "goal"], rows)
            + "\n\nReading one 1024 x 1024 x 3 float32 entry (medians of 31 alternating calls, page cache warm):\n\n"
            + table(["read", "ms", "ratio"], read_rows))
    write_section("cache", "Cache: cold, warm, late change, entry reads", body)


if __name__ == "__main__":
    main()
