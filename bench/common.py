"""Helpers shared by the benchmarks: timing with medians, peak memory, result tables.

Every benchmark compares against a baseline timed in the same run (the machines are shared and
noisy), prints its table and writes it to ``bench/results/<name>.md``; ``bench/run_all.py``
gathers those sections into ``bench/RESULTS.md``.
"""

from __future__ import annotations

import os
import pathlib
import platform
import statistics
import sys
import time
import tracemalloc

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
RESULTS_DIR = ROOT / "bench" / "results"

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def timeit(fn, repeat: int = 3, warmup: int = 1) -> float:
    """Median wall seconds of ``repeat`` calls of ``fn()`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def peak_python_memory(fn) -> int:
    """Peak bytes allocated through Python's allocator (numpy arrays included) during ``fn()``."""
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def machine() -> str:
    return (f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"{platform.platform()}")


def write_section(name: str, title: str, body: str) -> pathlib.Path:
    """Print a section and save it as ``bench/results/<name>.md`` (gathered by run_all)."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    text = f"## {title}\n\n{body.strip()}\n"
    print(text)
    path = RESULTS_DIR / f"{name}.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def run_recipe(folder: pathlib.Path, store, sets=()):
    """Run ``folder/recipe.yaml`` in this process; returns (report, wall seconds)."""
    from graph.context import Context
    from graph.registry import default_registry
    from graph.plan import prepare
    from graph.runner import run_plan

    plan = prepare(folder / "recipe.yaml", default_registry(), sets=list(sets))
    t0 = time.perf_counter()
    outcome = run_plan(plan, store, Context(quiet=True), folder / "out")
    wall = time.perf_counter() - t0
    if outcome.error:
        raise outcome.error
    return outcome.report, wall
