"""Start-up: the first run after install against the second, and a fully cached run.

What a user sees, each command in a fresh process as typed:

1. Kernels compiled at install. With an empty numba cache (a fresh clone), the demo's node time
   (the run report's per-node seconds, summed) without warming, then ``python -m nodes.warm``
   (what ``make`` runs at install) followed by a first and a second run. Goal: first <= 1.5 x
   second.
2. A fully cached ``relief run graphs/demo.yaml``: wall time, against the floor
   ``python -c "import numpy, networkx"`` timed alternately in the same run. Goal: <= 0.5 s.
3. Warm-process figures (one process, kernels loaded): the demo computed twice, then from the
   cache.
"""

from __future__ import annotations

import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import ROOT, table, write_section  # noqa: E402

RELIEF = str(pathlib.Path(sys.executable).parent / "relief")
DEMO = str(ROOT / "graphs" / "demo.yaml")
REPEAT = 7


def _env(numba_dir: pathlib.Path | None = None, **extra) -> dict:
    env = dict(os.environ, **extra)
    if numba_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_dir)
    return env


def _wall(cmd, env) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _node_seconds(tmp: pathlib.Path, env, name: str) -> tuple[float, float]:
    """(summed node seconds from the report, wall seconds) of one computing demo run."""
    report = tmp / f"{name}.json"
    wall = _wall([RELIEF, "run", DEMO, "--no-cache", "--out", str(tmp / name), "-q",
                  "--report", str(report)], env)
    nodes = json.loads(report.read_text())["nodes"]
    return sum(n["seconds"] for n in nodes.values()), wall


def first_and_second(tmp: pathlib.Path):
    cold_env = _env(tmp / "numba-cold")
    cold, cold_wall = _node_seconds(tmp, cold_env, "cold")
    env = _env(tmp / "numba-warm")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "nodes.warm"], env=env, cwd=ROOT, check=True,
                   stderr=subprocess.DEVNULL)
    warm = time.perf_counter() - t0
    first, first_wall = _node_seconds(tmp, env, "first")
    second, second_wall = _node_seconds(tmp, env, "second")
    return cold, cold_wall, warm, first, first_wall, second, second_wall


def cached_run(tmp: pathlib.Path):
    env = _env(None)
    cache = str(tmp / "cache")
    cmd = [RELIEF, "run", DEMO, "--cache-dir", cache, "--out", str(tmp / "cached"), "-q"]
    _wall(cmd, env)  # fills the cache and the output folder
    _wall(cmd, env)
    floor_cmd = [sys.executable, "-c", "import numpy, networkx"]
    runs, floors = [], []
    for _ in range(REPEAT):  # alternated, so that both see the same load on the machine
        floors.append(_wall(floor_cmd, env))
        runs.append(_wall(cmd, env))
    probe = subprocess.run(
        [sys.executable, "-c", "import runpy, sys; sys.argv = ['relief'] + sys.argv[1:]\n"
         "try:\n    runpy.run_path('cli.py', run_name='__main__')\nexcept SystemExit:\n    pass\n"
         "print(','.join(m for m in ('cv2', 'scipy', 'numba', 'trimesh', 'manifold3d', "
         "'OpenEXR') if m in sys.modules))", *cmd[1:]],
        env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    heavy = probe.stdout.strip().splitlines()[-1] if probe.stdout.strip() else ""
    return statistics.median(runs), statistics.median(floors), min(runs), min(floors), heavy


def warm_process(tmp: pathlib.Path):
    from graph.cache import DiskStore, NullStore
    from graph.context import Context
    from graph.registry import default_registry
    from graph.plan import prepare
    from graph.runner import run_plan

    plan = prepare(DEMO, default_registry())
    times = []
    for store in (NullStore(), NullStore(), DiskStore(tmp / "inproc"), DiskStore(tmp / "inproc")):
        t0 = time.perf_counter()
        outcome = run_plan(plan, store, Context(quiet=True), tmp / "inproc-out")
        times.append((time.perf_counter() - t0,
                      sum(r["seconds"] for r in outcome.report["nodes"].values())))
    return times


def main() -> int:
    subprocess.run([sys.executable, "-m", "compileall", "-q", "graph", "nodes", "cli.py"],
                   cwd=ROOT, check=True)  # as the install step does
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        cold, cold_wall, warm, first, first_wall, second, second_wall = first_and_second(tmp)
        cached, floor, cached_min, floor_min, heavy = cached_run(tmp)
        inproc = warm_process(tmp)
    ratio = first / second
    rows = [
        ["fresh clone, no warm-up: first run", cold, cold_wall, cold / second],
        ["`python -m nodes.warm` (install step)", "-", warm, "-"],
        ["first run after install", first, first_wall, ratio],
        ["second run", second, second_wall, 1.0],
    ]
    body = [
        "Each command in a fresh process, as a user types it; node time is the run report's "
        "per-node seconds summed (the demo, computed: `--no-cache`). The numba cache starts "
        "empty, as on a fresh clone.",
        "",
        table(["demo run", "node time (s)", "wall (s)", "node time / second run"], rows),
        "",
        f"Goal: first run after install <= 1.5 x the second: **{ratio:.2f} x** "
        f"({'met' if ratio <= 1.5 else 'NOT met'}). Without the warm-up the first run's node "
        f"time is {cold / second:.1f} x the second's.",
        "",
        table(["fully cached `relief run graphs/demo.yaml`", "median wall (s)", "min (s)"],
              [["the cached run", cached, cached_min],
               ["floor: `python -c \"import numpy, networkx\"`", floor, floor_min],
               ["cached run minus the floor", cached - floor, cached_min - floor_min]]),
        "",
        f"Medians of {REPEAT} runs of each, alternated. Goal: <= 0.5 s: **{cached:.2f} s** "
        f"({'met' if cached <= 0.5 else 'NOT met'} on this machine, where the floor alone is "
        f"{floor:.2f} s). Heavy modules the cached run imported: "
        f"{heavy or 'none of cv2, scipy, numba, trimesh, manifold3d, OpenEXR'}.",
        "",
        "Warm process (one process, `graph.runner.run_plan`, kernels already loaded):",
        "",
        table(["run in one process", "wall (s)", "node time (s)"],
              [["computed, first in the process", *inproc[0]],
               ["computed again", *inproc[1]],
               ["into an empty cache", *inproc[2]],
               ["from the cache", *inproc[3]]]),
    ]
    write_section("startup", "Start-up: kernels compiled at install, the fully cached run",
                  "\n".join(body))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
