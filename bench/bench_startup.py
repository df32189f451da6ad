"""Start-up: the first use of a fresh clone or install, the fully cached run, a late change.

What a user sees, each command as typed, timed by the wall clock:

1. A fresh clone (``git clone`` of this checkout's HEAD): ``make demo`` (virtual environment,
   ``pip install -e .`` from the network or pip's cache, the demo with its kernels compiled in
   parallel at its start), and in another fresh clone ``make test``.
2. A plain ``pip install .`` into a new virtual environment, no make: the first
   ``relief run graphs/demo.yaml`` (numba's cache empty), against the same first run with
   ``RELIEF_PRECOMPILE=0`` (every kernel compiled by the run itself, at its first call, one after
   the other: what a first run did before); then every shipped recipe ``--no-cache`` once the
   background compilation has finished, and again with it switched off, with the seconds each
   spent compiling (the parallel compilation before its first step, plus any kernel compiled
   in the run's own process).
3. A fully cached ``relief run graphs/demo.yaml`` against the floor
   ``python -c "import numpy, networkx"``, alternated, medians.
4. A late change (``relief.lambda``) of from_model.yaml on the armadillo at 1024 px: the node
   time of the steps it recomputes, each change in a new process, against the same changes in
   one process whose kernels are loaded; the difference is what loading the kernels costs.

Parts 1 and 2 take minutes (fresh environments, installs); ``--quick`` leaves them out
(``make bench`` runs them).
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from bench.common import RESULTS_DIR, ROOT, SHARED_DATA, table, write_section  # noqa: E402

RELIEF = str(pathlib.Path(sys.executable).parent / "relief")
DEMO = str(ROOT / "graphs" / "demo.yaml")
REPEAT = 15
CHANGES = 5

# Runs `relief ARGS` in this interpreter and prints the seconds spent compiling: the parallel
# compilation before the first computing step, and numba's compilations in this process.
_COUNTING = r"""
import atexit, sys, time
from numba.core import event
import nodes.warm as warm
spent = {"ahead": 0.0, "here": 0.0}
depth = [0]
class L(event.Listener):
    def on_start(self, ev):
        depth[0] += 1
        if depth[0] == 1:
            self.t0 = time.perf_counter()
    def on_end(self, ev):
        depth[0] -= 1
        if depth[0] == 0:
            spent["here"] += time.perf_counter() - self.t0
event.register("numba:compile", L())
real = warm.compile_ahead
def timed(*a, **k):
    t0 = time.perf_counter()
    try:
        return real(*a, **k)
    finally:
        spent["ahead"] += time.perf_counter() - t0
warm.compile_ahead = timed
atexit.register(lambda: print("COMPILED %.3f %.3f" % (spent["ahead"], spent["here"]),
                              file=sys.stderr))
sys.argv = ["relief"] + sys.argv[1:]
import cli
code = cli.main()
sys.stdout.flush()
raise SystemExit(code)
"""


def _env(**extra) -> dict:
    env = dict(os.environ, **extra)
    env.pop("PYTEST_CURRENT_TEST", None)
    return env


def _user_env(results: pathlib.Path, **extra) -> dict:
    """The environment of a new user's shell: nothing of this checkout's (no PYTHONPATH, no
    virtual environment, bytecode written as Python does by default) and an empty result
    cache at ``results`` (the default one may hold this code's results already)."""
    env = _env(RELIEF_CACHE_DIR=str(results), **extra)
    for var in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONDONTWRITEBYTECODE"):
        env.pop(var, None)
    return env


def _timed(cmd, cwd, env, check=True, quiet=True) -> float:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL if quiet else None,
                         stderr=subprocess.DEVNULL if quiet else None)
    took = time.perf_counter() - t0
    if check and out.returncode:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({out.returncode})")
    return took


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _settle(below: float = 1.0, limit: float = 180.0) -> float:
    """Wait (at most ``limit`` s) for the 1-minute load to fall below ``below``, so that the
    short timings that follow the installs and the test suite are not taken in their wake
    (the parallel kernels are measured against a warm process); seconds waited."""
    t0 = time.perf_counter()
    while os.getloadavg()[0] >= below and time.perf_counter() - t0 < limit:
        time.sleep(5.0)
    return time.perf_counter() - t0


def _wait_background(pycache_root: pathlib.Path, limit: float = 900.0) -> float:
    """Wait for a background compilation (its lock under ``pycache_root``) to end; seconds."""
    import fcntl

    t0 = time.perf_counter()
    locks = list(pycache_root.rglob("relief-kernels.lock"))
    while locks and time.perf_counter() - t0 < limit:
        busy = False
        for path in locks:
            with open(path, "a+") as f:
                try:
                    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    fcntl.flock(f, fcntl.LOCK_UN)
                except OSError:
                    busy = True
        if not busy:
            break
        time.sleep(0.5)
    return time.perf_counter() - t0


def _computed(results: pathlib.Path) -> int:
    """How many node results a run stored in the result cache ``results`` (0: nothing was
    computed, so nothing was compiled either)."""
    return sum(1 for _ in results.rglob("manifest.json")) if results.exists() else 0


def _clone(tmp: pathlib.Path, name: str) -> pathlib.Path:
    dest = tmp / name
    subprocess.run(["git", "clone", "-q", str(ROOT), str(dest)], check=True)
    return dest


def fresh_clone(tmp: pathlib.Path) -> dict:
    env = _user_env(tmp / "results-clone", PIP_QUIET="1")
    out = {"load_before": _load()}
    demo = _clone(tmp, "clone-demo")
    out["make demo"] = _timed(["make", "demo"], demo, env)
    out["make demo: computed"] = _computed(tmp / "results-clone")
    out["make demo: background compilation after it"] = _wait_background(demo / "nodes")
    out["load_demo"] = _load()
    test = _clone(tmp, "clone-test")
    out["make test"] = _timed(["make", "test"], test, env, check=False)
    out["load_test"] = _load()
    return out


def _recipe_compiles(venv_py: pathlib.Path, clone: pathlib.Path, env, tmp, tag) -> dict:
    seconds = {}
    for recipe in sorted((clone / "graphs").glob("*.yaml")):
        out = subprocess.run([str(venv_py), "-c", _COUNTING, "run", str(recipe), "--no-cache",
                              "-q", "--out", str(tmp / f"{tag}-{recipe.stem}")],
                             cwd=tmp, env=env, capture_output=True, text=True)  # not the clone:
        # `python -c` imports from its working folder, and the installed copy is measured
        line = [ln for ln in out.stderr.splitlines() if ln.startswith("COMPILED")]
        ahead, here = map(float, line[-1].split()[1:]) if line else (float("nan"),) * 2
        seconds[recipe.stem] = (ahead + here, ahead, out.returncode)
    return seconds


def _clear_numba_cache(site: pathlib.Path):
    for pattern in ("*.nbi", "*.nbc", "relief-kernels-complete.txt"):
        for f in site.rglob(pattern):
            f.unlink()


def plain_pip(tmp: pathlib.Path) -> dict:
    env = _user_env(tmp / "results-pip")
    clone = _clone(tmp, "clone-pip")
    venv = tmp / "venv-pip"
    out = {"load_before": _load()}
    out["pip install ."] = _timed(["python3", "-m", "venv", str(venv)], tmp, env)
    out["pip install ."] += _timed([str(venv / "bin" / "pip"), "install", "-q", str(clone)],
                                   tmp, env)
    site = next((venv / "lib").glob("python3*/site-packages"))
    relief = str(venv / "bin" / "relief")
    report = tmp / "first.json"
    out["first run"] = _timed([relief, "run", "graphs/demo.yaml", "--out", str(tmp / "pip1"),
                               "-q", "--report", str(report)], clone, env)
    nodes = json.loads(report.read_text())["nodes"].values()
    out["first run: node seconds"] = sum(n["seconds"] for n in nodes)
    out["first run: computed"] = sum(n["status"] == "computed" for n in nodes)
    out["background compilation"] = _wait_background(site / "nodes")
    out["load_first"] = _load()
    out["later runs"] = _recipe_compiles(venv / "bin" / "python", clone, env, tmp, "bg")
    # the baseline: the same first run compiling each kernel at its first call
    _clear_numba_cache(site)
    off = dict(env, RELIEF_PRECOMPILE="0", RELIEF_CACHE_DIR=str(tmp / "results-pip0"))
    out["first run, compiled at first call"] = _timed(
        [relief, "run", "graphs/demo.yaml", "--out", str(tmp / "pip0"), "-q"], clone, off)
    out["later runs, no background"] = _recipe_compiles(
        venv / "bin" / "python", clone, dict(env, RELIEF_BACKGROUND_COMPILE="0"), tmp, "nobg")
    out["cache location"] = ", ".join(sorted({str(p.parent.relative_to(site)) for p in
                                              site.rglob("*.nbi")})[:3])
    return out


def cached_run(tmp: pathlib.Path):
    env = _env()
    cache = str(tmp / "cache")
    cmd = [RELIEF, "run", DEMO, "--cache-dir", cache, "--out", str(tmp / "cached"), "-q"]
    _timed(cmd, ROOT, env)  # fills the cache and the output folder
    _timed(cmd, ROOT, env)
    floor_cmd = [sys.executable, "-c", "import numpy, networkx"]
    runs, floors = [], []
    for _ in range(REPEAT):  # alternated, so that both see the same load on the machine
        floors.append(_timed(floor_cmd, ROOT, env))
        runs.append(_timed(cmd, ROOT, env))
    probe = subprocess.run(
        [sys.executable, "-c", "import runpy, sys; sys.argv = ['relief'] + sys.argv[1:]\n"
         "try:\n    runpy.run_path('cli.py', run_name='__main__')\nexcept SystemExit:\n    pass\n"
         "print(','.join(m for m in ('cv2', 'scipy', 'numba', 'trimesh', 'manifold3d', "
         "'OpenEXR') if m in sys.modules))", *cmd[1:]],
        env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    heavy = probe.stdout.strip().splitlines()[-1] if probe.stdout.strip() else ""
    return statistics.median(runs), statistics.median(floors), min(runs), min(floors), heavy


LATE = ["model", "relief", "solid", "look"]  # from_model's steps; a lambda change: the last 3


def _late_sets(mesh: pathlib.Path) -> list[str]:
    return [f"model.path={mesh}", "model.size=1024"]


# Runs `relief ARGS` and prints what loading kernels cost in this process: importing numba and
# numba's loads of cached kernels (Dispatcher.compile found in the cache), wall seconds.
_LOADING = r"""
import sys, time
spent = {"import": 0.0, "loads": 0.0, "n": 0}
import builtins
real_import = builtins.__import__
def timed_import(name, *a, **k):
    if name == "numba" and "numba" not in sys.modules:
        t0 = time.perf_counter()
        try:
            return real_import(name, *a, **k)
        finally:
            spent["import"] += time.perf_counter() - t0
            builtins.__import__ = real_import
            from numba.core import dispatcher
            compile_ = dispatcher.Dispatcher.compile
            def timed(self, sig):
                t0 = time.perf_counter()
                try:
                    return compile_(self, sig)
                finally:
                    spent["loads"] += time.perf_counter() - t0
                    spent["n"] += 1
            dispatcher.Dispatcher.compile = timed
    return real_import(name, *a, **k)
builtins.__import__ = timed_import
sys.argv = ["relief"] + sys.argv[1:]
import cli
code = cli.main()
print("LOADING %.4f %.4f %d" % (spent["import"], spent["loads"], spent["n"]), file=sys.stderr)
raise SystemExit(code)
"""


def late_change(tmp: pathlib.Path):
    """Node seconds of the steps a lambda change recomputes: new processes against one
    process with the kernels loaded (the same changes, the same cache contents)."""
    mesh = SHARED_DATA / "meshes" / "armadillo.obj"
    if not mesh.exists():
        return None
    recipe = str(ROOT / "graphs" / "from_model.yaml")
    env = _env()
    lambdas = [0.05 + 0.002 * (i + 1) for i in range(CHANGES)]
    cache = tmp / "late-new"
    base = [RELIEF, "run", recipe, "--cache-dir", str(cache), "-q"]
    for s in _late_sets(mesh):
        base += ["--set", s]
    _timed(base + ["--out", str(tmp / "late0")], ROOT, env)  # everything computed and cached
    new, new_wall, loading = [], [], []
    for i, lam in enumerate(lambdas):
        report = tmp / f"late{i}.json"
        new_wall.append(_timed(base + ["--set", f"relief.lambda={lam}", "--report", str(report),
                                       "--out", str(tmp / f"late{i}")], ROOT, env))
        nodes = json.loads(report.read_text())["nodes"]
        new.append(sum(n["seconds"] for n in nodes.values() if n["status"] == "computed"))
    for i, lam in enumerate(lambdas):  # the same changes again, measuring the loading inside
        out = subprocess.run([sys.executable, "-c", _LOADING, *base[1:], "--set",
                              f"relief.lambda={lam + 0.0005}", "--out", str(tmp / f"latel{i}")],
                             cwd=ROOT, env=env, capture_output=True, text=True)
        line = [ln for ln in out.stderr.splitlines() if ln.startswith("LOADING")]
        if line:
            imp, loads, n = line[-1].split()[1:]
            loading.append((float(imp), float(loads), int(n)))
    # the warm process: a child so that this one stays clean
    script = r"""
import json, sys, time, pathlib
from graph.cache import DiskStore
from graph.context import Context
from graph.registry import default_registry
from graph.plan import prepare
from graph.runner import run_plan
recipe, cache, out, sets, lambdas = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4]), json.loads(sys.argv[5])
reg = default_registry()
store = DiskStore(pathlib.Path(cache))
run_plan(prepare(recipe, reg, sets=sets), store, Context(quiet=True), pathlib.Path(out) / "w0")
res = []
for i, lam in enumerate(lambdas):
    plan = prepare(recipe, reg, sets=sets + [f"relief.lambda={lam}"])
    t0 = time.perf_counter()
    o = run_plan(plan, store, Context(quiet=True), pathlib.Path(out) / f"w{i + 1}")
    wall = time.perf_counter() - t0
    res.append([sum(r["seconds"] for r in o.report["nodes"].values() if r["status"] == "computed"), wall])
print("WARM" + json.dumps(res))
"""
    out = subprocess.run([sys.executable, "-c", script, recipe, str(tmp / "late-warm"),
                          str(tmp), json.dumps(_late_sets(mesh)), json.dumps(lambdas)],
                         cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    warm = json.loads([ln for ln in out.stdout.splitlines() if ln.startswith("WARM")][-1][4:])
    return (statistics.median(new), statistics.median(w for w, _ in warm),
            statistics.median(new_wall), statistics.median(x for _, x in warm),
            statistics.median(a for a, _, _ in loading) if loading else float("nan"),
            statistics.median(b for _, b, _ in loading) if loading else float("nan"),
            max((c for _, _, c in loading), default=0))


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    subprocess.run([sys.executable, "-m", "compileall", "-q", "graph", "nodes", "cli.py"],
                   cwd=ROOT, check=True)  # as the install step does
    body = []
    with tempfile.TemporaryDirectory(prefix="relief-startup-") as tmp:
        tmp = pathlib.Path(tmp)
        clone = pip = None
        heavy_file = RESULTS_DIR / "startup-heavy.json"
        RESULTS_DIR.mkdir(parents=True, exist_ok=True)
        if not quick:
            clone = fresh_clone(tmp)
            pip = plain_pip(tmp)
            heavy_file.write_text(json.dumps({"clone": clone, "pip": pip, "when": time.strftime(
                "%Y-%m-%d %H:%M UTC", time.gmtime())}))
        elif heavy_file.exists():  # the last full run's, said so below
            kept = json.loads(heavy_file.read_text())
            clone, pip = kept["clone"], kept["pip"]
            body.append(f"(The fresh-clone and plain-install tables are kept from the full run "
                        f"of {kept['when']}; `--quick` left them out.)\n")
        waited = _settle()
        cached, floor, cached_min, floor_min, heavy = cached_run(tmp)
        late_load = _load()
        late = late_change(tmp)
        shutil.rmtree(tmp, ignore_errors=True)
    if clone:
        body += [
            "A fresh clone of this checkout, each command timed as typed (machine load "
            f"{clone['load_before']} before, {clone['load_demo']} after `make demo`, "
            f"{clone['load_test']} after `make test`; 1-, 5- and 15-minute averages):", "",
            table(["fresh clone", "wall (s)", "goal (s)"],
                  [[f"`make demo` (venv, `pip install -e .`, the demo: "
                    f"{clone.get('make demo: computed', '?')} results computed)",
                    clone["make demo"], 60],
                   ["then the background compilation of the other kernels",
                    clone["make demo: background compilation after it"], "-"],
                   ["`make test` (another fresh clone: venv, extras, warm-up, tests)",
                    clone["make test"], 240]]), ""]
    if pip:
        later = pip["later runs"]
        nobg = pip["later runs, no background"]
        worst = max(later.items(), key=lambda kv: kv[1][0])
        worst_nobg = max(nobg.items(), key=lambda kv: kv[1][0])
        first, base = pip["first run"], pip["first run, compiled at first call"]
        body += [
            "A plain `pip install .` into a new virtual environment, no make (load "
            f"{pip['load_before']} before, {pip['load_first']} after the first run); numba's "
            f"cache is written beside the installed sources ({pip['cache location']}, "
            "site-packages being writable in a virtual environment):", "",
            table(["plain pip install", "wall (s)", "against the baseline"],
                  [["`pip install .` (venv and install)", pip["pip install ."], "-"],
                   [f"first `relief run graphs/demo.yaml` ({pip.get('first run: computed', '?')} "
                    "nodes computed), kernels compiled in parallel first",
                    first, f"{first / base:.2f} x"],
                   ["baseline: the same, each kernel compiled at its first call "
                    "(`RELIEF_PRECOMPILE=0`)", base, "1 x"],
                   ["the background compilation after the first run",
                    pip["background compilation"], "-"]]), "",
            f"Goal: first run <= 30 s: **{first:.1f} s** "
            f"({'met' if first <= 30 else 'NOT met'}).", "",
            table(["shipped recipe, `--no-cache`", "compiling (s), after the background one",
                   "of it in parallel first", "compiling (s), background off",
                   "of it in parallel first"],
                  [[name, *later[name][:2], *nobg[name][:2]] for name in sorted(later)]), "",
            f"Goal: no later run compiles for more than 5 s: worst **{worst[1][0]:.1f} s** "
            f"({worst[0]}; {'met' if worst[1][0] <= 5 else 'NOT met'}); with the background "
            f"compilation off, worst {worst_nobg[1][0]:.1f} s ({worst_nobg[0]}).", ""]
    body += [
        table(["fully cached `relief run graphs/demo.yaml`", "median wall (s)", "min (s)"],
              [["the cached run", cached, cached_min],
               ["floor: `python -c \"import numpy, networkx\"`", floor, floor_min],
               ["cached run / floor", cached / floor, cached_min / floor_min]]), "",
        f"Medians of {REPEAT} runs of each, alternated (load {_load()}). Goal: <= 1.5 x the "
        f"floor: **{cached / floor:.2f} x** ({'met' if cached <= 1.5 * floor else 'NOT met'}). "
        "Heavy modules the cached run imported: "
        f"{heavy or 'none of cv2, scipy, numba, trimesh, manifold3d, OpenEXR'}.", ""]
    if late:
        new, warm, new_wall, warm_wall, imp, loads, n = late
        body += [
            table(["late change: from_model, armadillo, 1024 px, `relief.lambda`",
                   "node time (s)", "wall (s)"],
                  [["each change in a new process", new, new_wall],
                   ["the same changes in one process, kernels loaded", warm, warm_wall],
                   ["new process - warm process", new - warm, new_wall - warm_wall],
                   ["of it, measured in the new process: importing numba", imp, "-"],
                   [f"of it, measured in the new process: loading {n} cached kernels", loads,
                    "-"]]), "",
            f"Medians of {CHANGES} changes (load {late_load} at their start; the cached runs "
            f"and these waited {waited:.0f} s for the 1-minute load to fall below 1 after the "
            "installs and the suite). Node time: the steps recomputed; the rest of the "
            "difference is the other libraries the steps import and the pages a new process "
            f"touches for the first time. Goal: <= 0.3 s for loading the kernels: **{imp + loads:.2f} s** "
            f"(numba's import and its loads; {'met' if imp + loads <= 0.3 else 'NOT met'}).",
            ""]
    write_section("startup", "Start-up: a fresh clone, a plain install, the cached run, a late "
                  "change", "\n".join(body))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
