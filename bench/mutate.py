"""Mutation sample: how many small bugs planted in the code the tests catch (``make mutate``).

For each module picked (by default every module of ``graph/``, ``nodes/`` and ``studio/``), a
seeded sample of its mutants (see :mod:`bench.mutants`) is run against the module's tests: the
tests of the engine (``tests/graph/``) for a ``graph/`` module; the mirrored test file for a
node or studio module (``tests/nodes/test_mesh_io.py`` for ``nodes/mesh_io.py``, the package's
for a module of a package, all of its folder's tests where there is neither); and every test
file that imports the module by name. The seed is the day's date (``YYYYMMDD``) unless
``--seed`` gives one, so the tests are not fitted to one sample; a run prints it, and the same
seed draws the same sample again.

A first run of those tests on the unchanged code records which lines of the sampled modules each
test runs (its own process and the Python processes it starts) and how long it takes. A mutant
then runs only the tests that run one of its lines, fastest first, stopping at the first failure,
in a private copy of the repository, under ``nice -n 15``, with a time limit. A mutant in code run
at import time, or inside a compiled (numba) kernel where lines cannot be traced, runs all of
the module's tests. A mutant whose lines no test runs survives without a run.

A mutant is killed when a test fails (or the run times out), survives when every test passes.
Mutants shown to be equivalent to the original are listed, with the reason, in
``bench/mutation_equivalent.yaml`` and left out of the kill rate. The table goes to
``bench/results/mutation.md`` (gathered into ``bench/RESULTS.md``); every mutant's outcome to
``out/mutation/results.json``.

Usage: ``bench/mutate.py [--seed N] [--per-module 12] [--jobs 2] [--module GLOB ...]``;
``--list`` prints the sample, ``--show KEY`` a mutant's diff, ``--survivors`` runs again only
the mutants that survived last time (without rewriting the results section).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import difflib
import fnmatch
import json
import os
import pathlib
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402

from bench.mutants import Mutant, find_mutants, sample  # noqa: E402
from bench.mutate_plugin import TIMED_OUT  # noqa: E402

RESULTS_MD = ROOT / "bench" / "results" / "mutation.md"
RESULTS_JSON = ROOT / "out" / "mutation" / "results.json"
EQUIVALENT = ROOT / "bench" / "mutation_equivalent.yaml"
COLLECT = "<collect>"

TOPS = ("graph", "nodes", "studio")  # the folders whose modules are mutated
DEFAULT_PER_MODULE = 12
WORST = 5  # modules named as the weakest in the summary


def date_seed(today=None) -> int:
    """The default seed: the date as ``YYYYMMDD`` (UTC)."""
    import datetime

    today = today or datetime.datetime.now(datetime.timezone.utc).date()
    return int(today.strftime("%Y%m%d"))


# -- what to mutate and which tests judge it -------------------------------------------------
def discover(root: pathlib.Path) -> list[str]:
    """Every Python module under graph/, nodes/ and studio/, as repository-relative posix
    paths."""
    found = []
    for top in TOPS:
        for p in sorted((root / top).rglob("*.py")):
            if "__pycache__" not in p.parts:
                found.append(p.relative_to(root).as_posix())
    return found


def pick(modules: list[str], patterns) -> list[str]:
    return [m for m in modules if any(fnmatch.fnmatchcase(m, pat) for pat in patterns)]


def tests_for(module: str, root: pathlib.Path) -> list[str]:
    """The test files that judge ``module``.

    A node module (``nodes/...``): its mirrored test file (``tests/nodes/test_mesh_io.py``), or
    its package's (``tests/nodes/test_solve.py`` for ``nodes/solve/poisson.py``), or all of
    ``tests/nodes/`` when it has neither. An engine module (``graph/...``): all of
    ``tests/graph/``, since the engine is tested as a whole, through the command line, as much
    as module by module. Either way, plus every test file importing the module by name."""
    parts = module[:-3].split("/")
    if parts[-1] == "__init__":
        parts = parts[:-1]
    tests = root / "tests"
    chosen: list[pathlib.Path] = []
    if parts[0] == "graph":
        chosen += sorted((tests / "graph").rglob("test_*.py"))
    else:
        # nodes/solve/poisson.py -> tests/nodes/solve/test_poisson.py, else
        # tests/nodes/test_solve.py
        for i in range(len(parts) - 1, 0, -1):
            folder, name = tests.joinpath(*parts[:i]), parts[i]
            cand = sorted(folder.glob(f"test_{name}.py")) + sorted(folder.glob(f"test_{name}_*.py"))
            if (folder / name).is_dir():
                cand += sorted((folder / name).rglob("test_*.py"))
            if cand:
                chosen += cand
                break
        if not chosen:
            chosen += sorted((tests / parts[0]).rglob("test_*.py"))
    dotted = ".".join(parts)
    pkg, _, leaf = dotted.rpartition(".")
    d, p, leaf = re.escape(dotted), re.escape(pkg), re.escape(leaf)
    pattern = re.compile(rf"^\s*(from\s+{d}\s+import|import\s+{d}\b|"
                         rf"from\s+{p}\s+import\s+[^\n]*\b{leaf}\b)", re.M)
    for t in sorted(tests.rglob("test_*.py")):
        if t not in chosen and pattern.search(t.read_text(errors="replace")):
            chosen.append(t)
    return [t.relative_to(root).as_posix() for t in chosen]


# -- private copies of the repository ----------------------------------------------------------
def _repo_files(root: pathlib.Path) -> list[str]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=root,
                         capture_output=True, check=True).stdout.decode()
    files = [f for f in out.split("\0") if f and (root / f).is_file()]
    # the numba kernel cache beside the sources, so the copies start warm
    for top in ("graph", "nodes"):
        for p in (root / top).rglob("__pycache__/*.nb[ic]"):
            files.append(p.relative_to(root).as_posix())
    return files


def make_copy(root: pathlib.Path, dest: pathlib.Path, files: list[str]):
    for f in files:
        target = dest / f
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / f, target)


def _env(copy: pathlib.Path, extra: dict) -> dict:
    env = dict(os.environ)
    env.update({"PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1",
                "RELIEF_CACHE_DIR": str(copy.parent / "cache"), "PYTHONHASHSEED": "0"})
    env.pop("RELIEF_MUTATE_RECORD", None)
    env.pop("RELIEF_MUTATE_SELECT", None)
    env.update(extra)
    return env


_RUNNING: set = set()


def _kill(proc):
    """End a test run and every process it started (its own session)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.communicate()


def run_tests(copy: pathlib.Path, tests: list[str], extra_env: dict, timeout: float | None,
              first_failure: bool = True) -> tuple[str, float, str]:
    """Run pytest in ``copy``: ("passed" | "failed" | "timeout" | "error", seconds, tail)."""
    cmd = ["nice", "-n", "15", sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
           "-p", "bench.mutate_plugin", "--no-header", "-rN", *(["-x"] if first_failure else []),
           *tests]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=copy, env=_env(copy, extra_env), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)
    _RUNNING.add(proc)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill(proc)
        return "timeout", time.perf_counter() - t0, ""
    finally:
        _RUNNING.discard(proc)
    took = time.perf_counter() - t0
    tail = out.decode(errors="replace")[-3000:]
    # pytest: 0 all passed, 1 some failed, 2 interrupted (a collection error: the mutant broke
    # an import); killed by a signal: the mutant crashed the interpreter (a test fails too);
    # anything else is a problem of the run, not a verdict
    rc = proc.returncode
    if rc == TIMED_OUT:
        return "timeout", took, ""
    status = "failed" if rc < 0 else {0: "passed", 1: "failed", 2: "failed"}.get(rc, "error")
    return status, took, tail


# -- the run ---------------------------------------------------------------------------------
def load_equivalent() -> dict[str, str]:
    if not EQUIVALENT.is_file():
        return {}
    data = yaml.safe_load(EQUIVALENT.read_text()) or []
    return {e["mutant"]: e["why"] for e in data}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=None,
                    help="the sample's seed (default: today's date, YYYYMMDD)")
    ap.add_argument("--per-module", type=int, default=DEFAULT_PER_MODULE)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--module", action="append",
                    help="glob over graph/, nodes/ and studio/ modules (default: all of them)")
    ap.add_argument("--list", action="store_true", help="print the sample and stop")
    ap.add_argument("--show", metavar="KEY", help="print the diff of one mutant and stop")
    ap.add_argument("--survivors", action="store_true",
                    help="run only the mutants that survived the last run")
    ap.add_argument("--only", action="append", metavar="KEY", help="run only this mutant")
    args = ap.parse_args(argv)
    if args.seed is None:
        args.seed = date_seed()
    print(f"mutation sample: seed {args.seed}", file=sys.stderr)

    modules = discover(ROOT)
    if args.module:
        modules = pick(modules, args.module)
    sources = {m: (ROOT / m).read_bytes() for m in modules}
    every = {m: find_mutants(m, sources[m]) for m in modules}
    picked = {m: sample(every[m], args.per_module, args.seed) for m in modules}
    picked = {m: ms for m, ms in picked.items() if ms}
    if args.show:
        for ms in every.values():
            for mu in ms:
                if mu.key == args.show:
                    old = sources[mu.module].decode().splitlines(keepends=True)
                    new = mu.apply(sources[mu.module]).decode().splitlines(keepends=True)
                    sys.stdout.writelines(difflib.unified_diff(old, new, mu.module, mu.module))
                    return 0
        print(f"no mutant {args.show}", file=sys.stderr)
        return 2
    if args.list:
        for m, ms in picked.items():
            print(f"{m}: {len(ms)} of {len(every[m])}")
            for mu in ms:
                print(f"  L{mu.line} {mu.kind:6} {mu.key}")
        return 0
    only = set(args.only or ())
    partial = bool(only) or args.survivors
    if args.survivors:
        if not RESULTS_JSON.is_file():
            print(f"no {RESULTS_JSON.relative_to(ROOT)}: run the whole sample first",
                  file=sys.stderr)
            return 2
        last = json.loads(RESULTS_JSON.read_text())
        only |= {r["key"] for r in last["mutants"] if r["status"] in ("survived", "uncovered")}
    if only:
        picked = {m: [mu for mu in ms if mu.key in only] for m, ms in picked.items()}
        picked = {m: ms for m, ms in picked.items() if ms}
    if not picked:
        print("no mutant to run", file=sys.stderr)
        return 2
    tests = {m: tests_for(m, ROOT) for m in picked}
    t_start = time.perf_counter()

    work = pathlib.Path(tempfile.mkdtemp(prefix="relief-mutate-"))
    try:
        shared = ROOT.parent / "shared"
        if shared.is_dir():
            (work / "shared").symlink_to(shared)
        files = _repo_files(ROOT)
        copies = []
        for i in range(max(1, args.jobs)):
            c = work / f"w{i}" / "repo"
            make_copy(ROOT, c, files)
            (c.parent / "shared").symlink_to(shared) if shared.is_dir() else None
            site = c.parent / "site"
            site.mkdir()
            (site / "sitecustomize.py").write_text(
                "import bench.mutate_trace as _t\n_t.trace_child()\n")
            copies.append(c)

        # 1. the tests on the unchanged code: must pass; which lines each test runs, how long
        c0 = copies[0]
        all_tests = sorted({t for ts in tests.values() for t in ts})
        record = work / "record.json"
        targets = os.pathsep.join(str(c0 / m) for m in picked)
        print(f"recording {len(all_tests)} test files over {len(picked)} modules", flush=True)
        status, took, tail = run_tests(c0, all_tests, {
            "RELIEF_MUTATE_RECORD": str(record), "RELIEF_MUTATE_TARGETS": targets,
            "PYTHONPATH": f"{c0}{os.pathsep}{c0.parent / 'site'}"}, None, first_failure=False)
        rec = json.loads(record.read_text()) if record.is_file() else None
        failing = rec["failed"] if rec else []
        if status != "passed" and (rec is None or not failing
                                   or len(failing) > max(3, len(rec["durations"]) // 50)):
            print(tail)
            print("the tests fail on the unchanged code: no mutation score", file=sys.stderr)
            return 1
        # a test that fails on the unchanged code (a race that the slower, traced run loses)
        # cannot judge a mutant: it is left out, and named in the results
        durations: dict[str, float] = {t: s for t, s in rec["durations"].items()
                                       if t not in failing}
        if failing:
            print(f"left out, failing on the unchanged code: {', '.join(failing)}", flush=True)
        by_file: dict[str, dict[str, set]] = {}  # module -> test -> lines
        for test, per_file in rec["lines"].items():
            for f, lines in per_file.items():
                rel = pathlib.Path(f).relative_to(c0).as_posix()
                by_file.setdefault(rel, {})[test] = set(lines)
        print(f"recorded in {took:.0f} s", flush=True)

        # 2. the mutants
        equivalent = load_equivalent()
        pool: queue.Queue = queue.Queue()
        for c in copies:
            pool.put(c)
        jobs = [(m, mu) for m, ms in picked.items() for mu in ms]

        def judge(m: str, mu: Mutant) -> dict:
            module_tests = set(tests[m])
            ids = [t for t in durations if t.split("::")[0] in module_tests]
            runs = by_file.get(m, {})
            span = range(mu.line, mu.end_line + 1)
            ran = {t for t, lines in runs.items() if any(n in lines for n in span)}
            if not mu.in_function or COLLECT in ran:
                chosen, why = ids, "import time"
            elif mu.jit:
                chosen, why = ids, "kernel"
            else:
                chosen, why = [t for t in ids if t in ran], "lines"
            res = {"key": mu.key, "module": m, "line": mu.line, "kind": mu.kind,
                   "what": mu.what, "tests": len(chosen), "selected_by": why}
            if not chosen:
                res.update(status="uncovered", seconds=0.0)
                return res
            # a backstop: each test has its own limit (bench/mutate_plugin.py)
            limit = 60 + sum(10 + 4 * durations.get(t, 1.0) for t in chosen)
            files = sorted({t.split("::")[0] for t in chosen})
            copy = pool.get()
            target = copy / m
            st = os.stat(target)
            select = copy.parent / "select.json"
            try:
                select.write_text(json.dumps({"tests": chosen, "seconds": durations}))
                target.write_bytes(mu.apply(sources[m]))
                # a new time stamp per mutant: no stale .pyc, no stale numba cache
                stamp = time.time_ns() + 10**9
                os.utime(target, ns=(stamp, stamp))
                status, took, tail = run_tests(copy, files, {"RELIEF_MUTATE_SELECT": str(select)},
                                               limit)
            finally:
                target.write_bytes(sources[m])
                os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns))
                pool.put(copy)
            res["seconds"] = round(took, 2)
            res["status"] = {"failed": "killed", "passed": "survived"}.get(status, status)
            if status == "error":
                res["tail"] = tail[-600:]
            return res

        results = []
        with concurrent.futures.ThreadPoolExecutor(max(1, args.jobs)) as ex:
            futs = {ex.submit(judge, m, mu): mu for m, mu in jobs}
            for i, fut in enumerate(concurrent.futures.as_completed(futs), 1):
                r = fut.result()
                results.append(r)
                print(f"[{i}/{len(jobs)}] {r['status']:9} {r['seconds']:6.1f} s "
                      f"{r['module']}:{r['line']} {r['what'][:70]}", flush=True)
    finally:
        for proc in list(_RUNNING):
            _kill(proc)
        shutil.rmtree(work, ignore_errors=True)

    for r in results:
        if r["key"] in equivalent:
            r["equivalent"] = equivalent[r["key"]]
    total = time.perf_counter() - t_start
    summary = summarise(results, picked, every)
    if partial:
        print(render(summary, results, args, total, every, picked, failing))
        return 0
    RESULTS_JSON.parent.mkdir(parents=True, exist_ok=True)
    RESULTS_JSON.write_text(json.dumps({"seed": args.seed, "per_module": args.per_module,
                                        "seconds": round(total), "mutants": sorted(
                                            results, key=lambda r: (r["module"], r["line"]))},
                                       indent=1))
    text = render(summary, results, args, total, every, picked, failing)
    RESULTS_MD.parent.mkdir(parents=True, exist_ok=True)
    RESULTS_MD.write_text(text)
    print(text)
    from bench.run_all import gather
    gather(f"`make mutate` ({total:.0f} s)")
    bad = [r for r in results if r["status"] == "error"]
    return 1 if bad else 0


def summarise(results, picked, every):
    rows = []
    for m in picked:
        rs = [r for r in results if r["module"] == m]
        killed = sum(r["status"] in ("killed", "timeout") for r in rs)
        eq = sum(1 for r in rs if r.get("equivalent") and r["status"] in ("survived",
                                                                           "uncovered"))
        survived = sum(r["status"] in ("survived", "uncovered") for r in rs) - eq
        errors = sum(r["status"] == "error" for r in rs)
        scored = killed + survived
        rows.append((m, len(every[m]), len(rs), killed, survived, eq, errors,
                     killed / scored if scored else float("nan")))
    return rows


def render(rows, results, args, total, every, picked, failing=()) -> str:
    k = sum(r[3] for r in rows)
    s = sum(r[4] for r in rows)
    e = sum(r[5] for r in rows)
    n = sum(r[2] for r in rows)
    err = sum(r[6] for r in rows)
    lines = ["## Mutation sample (`make mutate`)\n",
             f"Seed {args.seed}, at most {args.per_module} mutants per module drawn from all of "
             f"its mutants (see `bench/mutants.py` for the kinds), {n} mutants in all, run against "
             f"each module's tests (`bench/mutate.py`) in {total / 60:.1f} min with "
             f"{args.jobs} jobs under `nice -n 15`. A killed mutant fails a test or times out; "
             "equivalent mutants (`bench/mutation_equivalent.yaml`) are left out of the rate.\n",
             "| module | mutants | sampled | killed | survived | equivalent | errors | kill rate |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for m, total_m, sampled, killed, survived, eq, errors, rate in rows:
        lines.append(f"| `{m}` | {total_m} | {sampled} | {killed} | {survived} | {eq} | "
                     f"{errors} | {100 * rate:.1f}% |")
    rate = k / (k + s) if k + s else float("nan")
    lines.append(f"| **all** | {sum(len(every[m]) for m in picked)} | {n} | {k} | {s} | {e} | "
                 f"{err} | **{100 * rate:.1f}%** |")
    scored = sorted((r for r in rows if r[3] + r[4]), key=lambda r: (r[7], r[0]))
    if scored:
        lines += ["", f"Weakest {min(WORST, len(scored))} modules: "
                  + ", ".join(f"`{r[0]}` {100 * r[7]:.0f}%" for r in scored[:WORST]) + "."]
    surv = sorted((r for r in results if r["status"] in ("survived", "uncovered")
                   and not r.get("equivalent")), key=lambda r: (r["module"], r["line"]))
    if surv:
        lines += ["", "Surviving mutants (a test that fails on each is missing):", ""]
        lines += [f"- `{r['module']}:{r['line']}` {r['what']}"
                  + (" (no test runs this line)" if r["status"] == "uncovered" else "")
                  for r in surv]
    eqs = sorted((r for r in results if r.get("equivalent")), key=lambda r: (r["module"],
                                                                              r["line"]))
    if eqs:
        lines += ["", "Equivalent mutants (left out of the rate):", ""]
        lines += [f"- `{r['module']}:{r['line']}` {r['what']}: {r['equivalent']}"
                  + (" **(but killed: not equivalent)**" if r["status"] in ("killed", "timeout")
                     else "") for r in eqs]
    if failing:
        lines += ["", "Left out of every run, failing on the unchanged code in the traced "
                  "recording run: " + ", ".join(f"`{t}`" for t in failing) + "."]
    errs = [r for r in results if r["status"] == "error"]
    if errs:
        lines += ["", "Runs that ended in an error (no verdict):", ""]
        lines += [f"- `{r['module']}:{r['line']}` {r['what']}" for r in errs]
    return "\n".join(lines) + "\n"


def _terminate(signum, frame):
    raise KeyboardInterrupt


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, _terminate)
    raise SystemExit(main())
