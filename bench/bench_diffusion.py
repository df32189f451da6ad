"""Benchmark: 1000 iterations of sketch_to_base (the gradient-vector-flow diffusion of
equation (basenormal)) at 1024 x 1024, against a straightforward numpy loop of the same update
(np.roll Laplacian, replicated border) timed in the same run.

Both run the diffusion on the full 1024 x 1024 grid (``work_size=0``); the default 128 px work
grid is timed too, for information.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from common import machine, table, timeit, write_section  # noqa: E402  (sets sys.path)
from nodes.photo import edge_map_gradient, gvf_step_size, sketch_to_base

SIZE = 1024
ITERATIONS = 1000
OMEGA, Z, EDGE_BLUR = 1.0, 0.5, 2.0


def strokes(size: int = SIZE) -> np.ndarray:
    m = np.zeros((size, size), np.uint8)
    cv2.circle(m, (size // 2, size // 2), size // 3, 1, 2)
    cv2.ellipse(m, (size // 3, size // 3), (size // 8, size // 12), 30, 0, 300, 1, 2)
    cv2.line(m, (size // 10, size - size // 8), (size - size // 10, size - size // 5), 1, 2)
    return m > 0


def roll_laplacian(a: np.ndarray) -> np.ndarray:
    lap = (np.roll(a, 1, 0) + np.roll(a, -1, 0) + np.roll(a, 1, 1) + np.roll(a, -1, 1)
           - 4 * a)
    # replicated border: the wrapped-around neighbour is replaced by the pixel itself
    lap[0] += a[0] - a[-1]
    lap[-1] += a[-1] - a[0]
    lap[:, 0] += a[:, 0] - a[:, -1]
    lap[:, -1] += a[:, -1] - a[:, 0]
    return lap


def baseline(sk: np.ndarray) -> np.ndarray:
    """sketch_to_base with the diffusion written as a plain numpy loop."""
    grad, _ = edge_map_gradient(sk, EDGE_BLUR, 0)
    ex, ey = grad[..., 0], grad[..., 1]
    c = (OMEGA * (ex * ex + ey * ey)).astype(np.float32)
    tau = np.float32(gvf_step_size(OMEGA, float(c.max()) / OMEGA))
    u, v = ex.copy(), ey.copy()
    for _ in range(ITERATIONS):
        u = u + tau * (roll_laplacian(u) - c * (u - ex))
        v = v + tau * (roll_laplacian(v) - c * (v - ey))
    n = np.stack([u, v, np.full_like(u, Z)], -1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def ours(sk: np.ndarray, work_size: int = 0) -> np.ndarray:
    return sketch_to_base(sk, omega=OMEGA, iterations=ITERATIONS, z=Z, edge_blur=EDGE_BLUR,
                          work_size=work_size)


def main():
    sk = strokes()
    t0 = time.perf_counter()
    ours(strokes(64))                            # compile (or load) the kernel
    compile_s = time.perf_counter() - t0
    t_ours = timeit(lambda: ours(sk), repeat=3, warmup=1)
    t_default = timeit(lambda: ours(sk, 128), repeat=3, warmup=1)
    t0 = time.perf_counter()
    ref = baseline(sk)                           # one run: it is slow
    t_base = time.perf_counter() - t0
    diff = float(np.abs(ours(sk) - ref).max())
    rows = [
        ["numpy loop, np.roll Laplacian (baseline)", t_base, 1.0],
        ["sketch_to_base, numba kernel (one thread), work_size=0", t_ours, t_ours / t_base],
        ["sketch_to_base, default work_size=128", t_default, t_default / t_base],
    ]
    body = (
        f"{ITERATIONS} explicit steps of the gradient-vector-flow update on a {SIZE} x {SIZE} "
        f"sketch (omega = {OMEGA}, edge_blur = {EDGE_BLUR} px), including the edge map and the "
        f"normalisation. Goal: <= 0.3x the baseline at full resolution.\n\n"
        + table(["implementation", "seconds", "ratio to baseline"], rows)
        + f"\n\nMax abs difference of the normals, ours vs baseline: {diff:.2e} "
        f"(same update, float32). Kernel compile or cache load: {compile_s:.1f} s (not timed). "
        f"Machine: {machine()}; median of 3 runs for ours, 1 run for the baseline."
    )
    write_section("diffusion", "sketch_to_base diffusion (1000 iterations, 1024 x 1024)", body)


if __name__ == "__main__":
    main()
