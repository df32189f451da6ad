"""Compile numba kernels ahead of their first call, several at a time in worker processes, so
that runs load them from numba's on-disk cache (``python -m nodes.warm [RECIPE ...]``).

What to compile comes from :mod:`nodes.kernel_list`: every kernel signature that the shipped
recipes call (at their own size and at 48 px), by recipe name and by node type, with what each
took to compile. ``python -m nodes.warm --record`` writes that list by running them (kernels
are compiled for the argument types they meet: dtype, dimensions, layout, read-only or not).
Signatures of one kernel go to one worker (numba's index of a kernel is one file); the longest
compilations are handed out first, each to the next worker that is free.

A run (``graph.registry.before_compute``) asks :func:`prepare_kernels` for what its computing
steps need: missing signatures are compiled in parallel before the first step computes (a
first run after a plain ``pip install``). After such a run, one process detached from the
terminal compiles the rest of the list at the lowest priority (at most one at a time, writing
nothing but numba's cache); ``RELIEF_BACKGROUND_COMPILE=0`` keeps it from starting (it never
starts under CI or pytest). ``RELIEF_PRECOMPILE=0`` turns both off: kernels then compile at
their first call, as numba does by itself.
"""

from __future__ import annotations

import math
import os
import pathlib
import sys
import time

from graph.cache.base import Store

ROOT = pathlib.Path(__file__).resolve().parents[1]
SIZE = 48

# the paths of the solver (free boundary with and without lambda, the whole image), of the
# filter (the exact sum), of the mesh (cut along the mask, simplified) and of the carve node
# that the shipped recipes may not take
EXTRA = """
version: 1
name: warm
nodes:
  scene: {type: sample, params: {name: torus, size: 48}}
  direct: {type: bilateral_split, in: {normals: scene.normals}, params: {sigma_c: 1, method: direct}}
  grad: {type: gradient, in: {normals: direct.base}}
  h: {type: h_function, in: {like: scene.mask}, params: {kind: dome, height: 2}}
  free0: {type: solve, in: {gradient: grad, mask: scene.mask}, params: {boundary: free}}
  free1: {type: solve, in: {gradient: grad, mask: scene.mask, h: h},
          params: {boundary: free, lambda: 0.3}}
  zero1: {type: solve, in: {gradient: grad, mask: scene.mask, h: h}, params: {lambda: 0.3}}
  whole0: {type: solve, in: {gradient: grad}}
  whole1: {type: solve, in: {gradient: grad}, params: {boundary: free, lambda: 0.2}}
  cut: {type: mesh, in: {height: zero1, mask: scene.mask},
        params: {crop: mask, simplify_mm: 0.05, width_mm: 20}}
  plate: {type: mesh, in: {height: whole0}, params: {width_mm: 20}}
  carved: {type: carve, in: {height: zero1, mask: scene.mask}, params: {width_mm: 20}}
  bumps: {type: height_to_normals, in: {height: free1, mask: scene.mask}}
  strokes: {type: sketch, in: {image: sample_look}}
  sample_look: {type: shade, in: {height: free0}}
  base: {type: sketch_to_base, in: {sketch: strokes}, params: {iterations: 20, work_size: 0}}
"""

#: the environment switches (module docstring)
PRECOMPILE_ENV = "RELIEF_PRECOMPILE"
BACKGROUND_ENV = "RELIEF_BACKGROUND_COMPILE"


def _recipes(folder: pathlib.Path):
    yield from sorted((ROOT / "graphs").glob("*.yaml"))
    extra = folder / "warm.yaml"
    extra.write_text(EXTRA)
    yield extra


def _small(path: pathlib.Path, registry) -> list[str]:
    """--set overrides that shrink every node with a ``size`` param."""
    from graph.recipe import load_recipe

    recipe = load_recipe(path)
    return [f"{nid}.size={SIZE}" for nid, node in recipe.nodes.items()
            if node.type in registry.specs and registry.get(node.type).param("size")]


class _Quiet(Store):
    """A store that keeps nothing and finds nothing."""

    def get(self, key, ports):
        return None

    def put(self, key, ports, values):
        pass


def _exact_sums():
    """The filter's exact sums in their compiled form: taken only for more than
    ``bilateral.FEW_TERMS`` terms, which no 48 px recipe reaches (a whole 48 x 48 picture of
    foreground at sigma_c 3 does)."""
    import numpy as np

    from . import bilateral

    side, sigma_c = SIZE, 3.0
    assert side * side * (2 * math.ceil(3 * sigma_c) + 1) ** 2 > bilateral.FEW_TERMS
    rng = np.random.default_rng(0)
    n = np.dstack([rng.normal(0, 0.2, (side, side)), rng.normal(0, 0.2, (side, side)),
                   np.ones((side, side))]).astype(np.float32)
    bilateral.bilateral_filter(n, sigma_c, 0.9, method="direct")


def _banded_solve():
    """The multigrid's kernels of row bands side by side: taken only on levels of at least
    ``2 * multigrid.BAND_POINTS`` active points, which no 48 px recipe reaches, so a masked
    solve of a disc large enough for bands on its two finest levels (about 0.05 s)."""
    import numpy as np

    from .solve import multigrid, screened_poisson

    side = 480
    yy, xx = np.mgrid[0:side, 0:side] - (side - 1) / 2.0
    mask = xx * xx + yy * yy < (0.47 * side) ** 2
    assert mask.sum() // 4 >= 2 * multigrid.BAND_POINTS  # level 1 has bands too
    g = np.random.default_rng(0).normal(0.0, 0.1, (side, side, 2)).astype(np.float32)
    info: dict = {}
    screened_poisson(g, mask, None, 0.05, "zero", info=info)
    assert info["iterations"] > 0


def warm(verbose: bool = True) -> int:
    """Run the recipes at 48 px in this process, compiling what the list does not hold;
    returns how many failed (each is reported on stderr)."""
    from graph.context import Context  # the engine is imported only when warming
    from graph.execute import execute
    from graph.registry import default_registry
    from graph.plan import prepare

    import tempfile

    os.environ[PRECOMPILE_ENV] = "0"  # this process compiles what it meets itself
    registry = default_registry()
    failed = 0
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for path in _recipes(pathlib.Path(tmp)):
            t0 = time.perf_counter()
            try:
                plan = prepare(path, registry, sets=_small(path, registry),
                               preset_search=[ROOT / "graphs" / "presets"])
                execute(plan, _Quiet(), Context(quiet=True))
                status = "ok"
            except Exception as exc:  # noqa: BLE001 - warming is best effort; say what failed
                failed += 1
                status = f"failed ({type(exc).__name__}: {exc})"
            if verbose:
                print(f"warm: {path.name}: {status}, {time.perf_counter() - t0:.1f} s",
                      file=sys.stderr)
    for what, job in (("the filter's exact sums", _exact_sums),
                      ("the solve's row bands", _banded_solve)):
        try:
            job()
        except Exception as exc:  # noqa: BLE001 - best effort, as above
            failed += 1
            if verbose:
                print(f"warm: {what}: failed ({type(exc).__name__}: {exc})", file=sys.stderr)
    if verbose:
        print(f"warm: recipes at {SIZE} px in {time.perf_counter() - t_all:.1f} s",
              file=sys.stderr)
    return failed


# -- the list ---------------------------------------------------------------------------------

def entries(recipe: str | None = None, types=()) -> dict[str, dict[str, float]]:
    """``{kernel: {signature: seconds}}`` from the list: a listed recipe's (by name), else the
    union of the node types' (what they compiled first in any shipped recipe); everything when
    neither is given."""
    from . import kernel_list

    if recipe is None and not types:
        picks = range(len(kernel_list.ENTRIES))
    elif recipe in kernel_list.RECIPES:
        picks = kernel_list.RECIPES[recipe]
    else:
        picks = sorted({i for t in types for i in kernel_list.TYPES.get(t, ())})
    out: dict[str, dict[str, float]] = {}
    for i in picks:
        name, sig, seconds = kernel_list.ENTRIES[i]
        out.setdefault(name, {})[sig] = seconds
    return out


def missing(wanted: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """The part of ``wanted`` that numba's cache does not hold (imports numba)."""
    from . import jit

    out: dict[str, dict[str, float]] = {}
    for name, sigs in wanted.items():
        k = jit.kernel(name)
        if k is None:
            continue
        for text, seconds in sigs.items():
            try:
                sig = jit.parse_signature(text)
            except ValueError:
                continue
            if not jit.is_cached(k, sig):
                out.setdefault(name, {})[text] = seconds
    return out


def _worker() -> int:
    """``--worker``: compile the jobs read from stdin, one line each (a kernel and its
    signatures, tab-separated), answering one line per job on stdout."""
    from . import jit

    for line in sys.stdin:
        name, *sigs = line.rstrip("\n").split("\t")
        t0 = time.process_time()
        status = "ok"
        try:
            k = jit.kernel(name)
            if k is None:
                raise LookupError(f"no kernel {name}")
            for text in sigs:
                jit.compile_signature(k, jit.parse_signature(text))
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which goes on
            status = f"failed ({type(exc).__name__}: {exc})".replace("\n", " ")
        print(f"{time.process_time() - t0:.3f}\t{name}\t{status}", flush=True)
    return 0


def compile_ahead(wanted: dict[str, dict[str, float]], jobs: int | None = None,
                  nice: int = 0, say=None) -> int:
    """Compile ``wanted`` in ``jobs`` worker processes (default: one per core), the longest
    first; returns how many kernels failed. Blocks until all are done."""
    import selectors
    import subprocess

    todo = sorted(wanted.items(), key=lambda kv: -sum(kv[1].values()))
    if not todo:
        return 0
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    env = dict(os.environ, **{PRECOMPILE_ENV: "0", BACKGROUND_ENV: "0"})
    root = str(ROOT)
    env["PYTHONPATH"] = root + os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else root
    sel = selectors.DefaultSelector()
    procs = []
    failed = 0
    try:
        for _ in range(jobs):
            p = subprocess.Popen(
                [sys.executable, "-m", "nodes.warm", "--worker"], cwd=root, env=env,
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1,
                preexec_fn=(lambda: os.nice(nice)) if nice else None)
            procs.append(p)
            sel.register(p.stdout, selectors.EVENT_READ, p)

        def give(p) -> bool:
            if not todo:
                p.stdin.close()
                return False
            name, sigs = todo.pop(0)
            p.stdin.write("\t".join([name, *sigs]) + "\n")
            p.stdin.flush()
            return True

        busy = sum(give(p) for p in procs)
        while busy > 0:
            for key, _ in sel.select():
                p = key.data
                line = p.stdout.readline()
                if not line:  # the worker died: its job is lost (compiled at first call)
                    sel.unregister(p.stdout)
                    busy -= 1
                    failed += 1
                    continue
                seconds, name, status = line.rstrip("\n").split("\t", 2)
                if status != "ok":
                    failed += 1
                if say:
                    say(f"warm: {name}: {status}, {float(seconds):.1f} s")
                if not give(p):  # done: it ends once its input is closed
                    sel.unregister(p.stdout)
                    busy -= 1
    finally:
        for p in procs:
            if p.stdin and not p.stdin.closed:
                p.stdin.close()
        for p in procs:
            p.wait()
    return failed


def warm_list(recipes=(), jobs: int | None = None, say=None) -> int:
    """Compile what the listed recipes (by file or name; all of the list when none) need and
    numba's cache lacks; a second pass compiles what two workers wrote to one kernel's index
    at the same time (numba keeps the last). Returns the number of failures."""
    wanted: dict[str, dict[str, float]] = {}
    for r in recipes or [None]:
        name, types = (None, ()) if r is None else _recipe_name(r)
        for k, sigs in entries(name, types).items():
            wanted.setdefault(k, {}).update(sigs)
    failed = 0
    for _ in range(2):
        todo = missing(wanted)
        if not todo:
            break
        failed = compile_ahead(todo, jobs, say=say)
    if not recipes and not missing(wanted):
        _mark_complete()
    return failed


def _recipe_name(r: str) -> tuple[str, set]:
    """A recipe file's name and node types (a listed name alone when ``r`` is no file)."""
    path = pathlib.Path(r)
    if path.suffix in (".yaml", ".yml") and path.exists():
        from graph.recipe import load_recipe

        recipe = load_recipe(path)
        return recipe.name, {node.type for node in recipe.nodes.values()}
    return r, set()


# -- at run time --------------------------------------------------------------------------

_STARTED = {"background": False}


def _enabled(var: str) -> bool:
    return os.environ.get(var, "1") != "0"


def _marker() -> pathlib.Path | None:
    """The file saying that numba's cache holds the whole list, beside numba's cache of this
    module's kernels (so that it goes when that cache is removed)."""
    from . import jit

    k = jit.kernel("nodes.blur.pass_rows")
    try:
        return pathlib.Path(k.compiled._cache.cache_path) / "relief-kernels-complete.txt"
    except Exception:  # noqa: BLE001 - another numba
        return None


def _stamp() -> str:
    """numba's version and every kernel source file's size and modification time: what the
    cache's validity depends on."""
    import numba

    from . import kernel_list

    parts = [numba.__version__, sys.version.split()[0], kernel_list.DIGEST]
    for path in sorted((ROOT / "nodes").rglob("*.py")):
        st = path.stat()
        parts.append(f"{path.relative_to(ROOT)}:{st.st_size}:{st.st_mtime_ns}")
    return "\n".join(parts)


def _complete() -> bool:
    marker = _marker()
    try:
        return marker is not None and marker.read_text() == _stamp()
    except OSError:
        return False


def _mark_complete():
    marker = _marker()
    if marker is None:
        return
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        tmp = marker.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(_stamp())
        os.replace(tmp, marker)
    except OSError:
        pass


def prepare_kernels(plan, steps) -> None:
    """Before the first step of a run computes: compile in parallel the kernels that
    ``steps`` need and numba's cache lacks; schedule the background compilation of the rest
    (module docstring). Cached kernels are left to load at their first call (loading them on
    a thread ahead competed with the steps for the interpreter and cost more than it saved)."""
    if not _enabled(PRECOMPILE_ENV):
        return
    from . import kernel_list

    types = {s.spec.type for s in steps}
    if not any(t in kernel_list.TYPES for t in types):
        return
    known = plan.recipe.name in kernel_list.RECIPES
    wanted = entries(plan.recipe.name if known else None, types)
    if not _complete():
        todo = missing(wanted)
        if todo:
            _stop_background()  # its one process at nice 19 would compete with the workers
            compile_ahead(todo)
        _background_later()  # (again) for the rest


def _background_later():
    """At the end of this process, start the background compilation (once)."""
    if _STARTED["background"] or not _enabled(BACKGROUND_ENV) or os.environ.get("CI") \
            or "PYTEST_CURRENT_TEST" in os.environ:
        return
    import atexit

    _STARTED["background"] = True
    atexit.register(_spawn_background)


def _spawn_background():
    import subprocess

    env = dict(os.environ, **{PRECOMPILE_ENV: "0", BACKGROUND_ENV: "0"})
    root = str(ROOT)
    env["PYTHONPATH"] = root + os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else root
    try:
        subprocess.Popen([sys.executable, "-m", "nodes.warm", "--background"], cwd=root, env=env,
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True, close_fds=True)
    except OSError:
        pass


def _lock_path() -> pathlib.Path | None:
    marker = _marker()
    return None if marker is None else marker.with_name("relief-kernels.lock")


def _background() -> int:
    """``--background``: at the lowest priority, compile what the list holds and the cache
    lacks, one kernel at a time in this process; another such process running: nothing."""
    import fcntl

    path = _lock_path()
    if path is None:
        return 0
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(path, "a+")
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return 0
    lock.seek(0)
    lock.truncate()
    lock.write(str(os.getpid()))
    lock.flush()
    os.nice(19)
    from . import jit

    todo = missing(entries())
    for name, sigs in sorted(todo.items(), key=lambda kv: -sum(kv[1].values())):
        k = jit.kernel(name)
        for text in sigs:
            try:
                jit.compile_signature(k, jit.parse_signature(text))
            except Exception:  # noqa: BLE001 - compiled at its first call instead
                pass
    if not missing(entries()):
        _mark_complete()
    return 0


def _stop_background():
    """End a background compilation still running (this warm-up does its work faster)."""
    import fcntl
    import signal

    path = _lock_path()
    if path is None or not path.exists():
        return
    try:
        with open(path, "a+") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return  # nobody holds it
            except OSError:
                pass
            f.seek(0)
            pid = int(f.read().strip() or 0)
            if pid > 0:  # the holder of the lock is alive and is a background compilation
                os.kill(pid, signal.SIGTERM)
    except (OSError, ValueError):
        pass


# -- recording the list -------------------------------------------------------------------

def _record_one(job: str) -> int:
    """``--record-one JOB``: run one recording job in this process and print, per step, the
    kernel signatures it added (with their compile seconds) as JSON."""
    import json

    from numba.core import event

    from graph.context import Context
    from graph.execute import execute
    from graph.registry import default_registry
    from graph.plan import prepare

    from . import jit

    os.environ[PRECOMPILE_ENV] = "0"
    costs: dict = {}
    depth = [0]

    class Listener(event.Listener):
        def on_start(self, ev):
            depth[0] += 1
            ev.data["t0"] = time.process_time()

        def on_end(self, ev):
            depth[0] -= 1
            if depth[0] == 0:
                d = ev.data["dispatcher"]
                name = f"{d.py_func.__module__}.{d.py_func.__qualname__}"
                key = (name, jit.signature_text(ev.data["args"]))
                costs[key] = costs.get(key, 0.0) + time.process_time() - ev.data["t0"]

    event.register("numba:compile", Listener())

    def snapshot():
        return {(k.name, jit.signature_text(s)) for k in jit.KERNELS for s in jit.signatures(k)}

    steps = []
    kind, arg, size = job.split(":", 2)
    if kind == "recipe":
        registry = default_registry()
        path = pathlib.Path(arg)
        if path.name == "warm.yaml":
            path.write_text(EXTRA)
        sets = _small(path, registry) if size == "small" else []
        plan = prepare(path, registry, sets=sets, preset_search=[ROOT / "graphs" / "presets"])
        before = [snapshot()]

        def on_start(step):
            before[0] = snapshot()

        def on_done(step, result, values):
            if result.status == "computed":
                steps.append((step.spec.type, sorted(snapshot() - before[0])))

        execute(plan, _Quiet(), Context(quiet=True), on_start=on_start, on_done=on_done)
        name = plan.recipe.name
    else:
        before = snapshot()
        {"exact": _exact_sums, "banded": _banded_solve}[arg]()
        steps.append((size, sorted(snapshot() - before)))
        name = None
    out = {"recipe": name, "steps": [
        [t, [[k, s, round(costs.get((k, s), 0.0), 3)] for k, s in new
             if _parses(s)]] for t, new in steps]}
    print("RECORD" + json.dumps(out))
    return 0


def _parses(text: str) -> bool:
    from . import jit

    try:
        return jit.signature_text(jit.parse_signature(text)) == text
    except ValueError:
        return False


def _record() -> int:
    """``--record``: write nodes/kernel_list.py from every shipped recipe (at 48 px and at its
    own size) and the warm-up's own paths, each run in a fresh process on one empty cache."""
    import hashlib
    import json
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        extra = pathlib.Path(tmp) / "warm.yaml"
        jobs = []
        for path in sorted((ROOT / "graphs").glob("*.yaml")):
            jobs += [f"recipe:{path}:small", f"recipe:{path}:full"]
        jobs += [f"recipe:{extra}:small", "call:exact:bilateral_split", "call:banded:solve"]
        env = dict(os.environ, NUMBA_CACHE_DIR=str(pathlib.Path(tmp) / "numba"),
                   **{PRECOMPILE_ENV: "0", BACKGROUND_ENV: "0"})
        index: dict = {}
        recipes: dict = {}
        types: dict = {}
        for job in jobs:
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-m", "nodes.warm", "--record-one", job],
                                 cwd=ROOT, env=env, capture_output=True, text=True)
            lines = [ln for ln in out.stdout.splitlines() if ln.startswith("RECORD")]
            if out.returncode or not lines:
                print(f"record: {job}: failed\n{out.stderr[-2000:]}", file=sys.stderr)
                return 1
            data = json.loads(lines[-1][len("RECORD"):])
            for t, new in data["steps"]:
                for k, s, seconds in new:
                    i = index.setdefault((k, s), [len(index), 0.0])
                    i[1] = max(i[1], seconds)
                    types.setdefault(t, set()).add(i[0])
                    if data["recipe"]:
                        recipes.setdefault(data["recipe"], set()).add(i[0])
            print(f"record: {job}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    ordered = sorted(index.items(), key=lambda kv: kv[1][0])
    entries_ = [(k, s, round(v[1], 2)) for (k, s), v in ordered]
    body = json.dumps([entries_, {r: sorted(v) for r, v in sorted(recipes.items())},
                       {t: sorted(v) for t, v in sorted(types.items())}], sort_keys=True)
    lines = ['"""The numba kernel signatures that the shipped recipes call, for the warm-up',
             "(nodes/warm.py): written by ``python -m nodes.warm --record``, not by hand.",
             "",
             "ENTRIES: (kernel, signature, compile seconds when recorded); RECIPES: recipe name",
             "-> indices into ENTRIES (at 48 px and at the recipe's own size); TYPES: node type",
             '-> the indices that its steps compiled first."""',
             "",
             f"DIGEST = {hashlib.sha256(body.encode()).hexdigest()[:16]!r}",
             "",
             "ENTRIES = ["]
    lines += [f"    ({k!r}, {s!r}, {v})," for k, s, v in entries_]
    lines += ["]", "", "RECIPES = {"]
    lines += [f"    {r!r}: {sorted(v)}," for r, v in sorted(recipes.items())]
    lines += ["}", "", "TYPES = {"]
    lines += [f"    {t!r}: {sorted(v)}," for t, v in sorted(types.items())]
    lines += ["}", ""]
    (ROOT / "nodes" / "kernel_list.py").write_text("\n".join(lines))
    return 0


def main(argv: list[str]) -> int:
    if argv[:1] == ["--worker"]:
        return _worker()
    if argv[:1] == ["--background"]:
        return _background()
    if argv[:1] == ["--record"]:
        return _record()
    if argv[:1] == ["--record-one"]:
        return _record_one(argv[1])
    import argparse

    parser = argparse.ArgumentParser(prog="python -m nodes.warm", description=__doc__.split(
        "\n\n")[0])
    parser.add_argument("recipes", nargs="*", help="recipe files or names (default: all)")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (one a core)")
    parser.add_argument("--recipes-at-48", action="store_true",
                        help="then run every shipped recipe at 48 px in this process, which "
                             "compiles whatever the list missed")
    args = parser.parse_args(argv)
    _stop_background()
    t0 = time.perf_counter()
    failed = warm_list(args.recipes, args.jobs,
                       say=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"warm: kernels compiled in {time.perf_counter() - t0:.1f} s"
          + (f", {failed} failed" if failed else ""), file=sys.stderr)
    if args.recipes_at_48:
        warm()
    return 0  # best effort: whatever failed compiles at its first call


def _register():
    from graph.registry import before_compute

    before_compute(prepare_kernels)


_register()

if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
