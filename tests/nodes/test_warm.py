"""The install step's warm-up runs every shipped recipe and its own at a small size: all of
them must stay valid, or their kernels would be compiled at a user's first run instead.

The list of kernels (nodes/kernel_list.py) is checked as the warm-up reads and records it, and
the compilation ahead with fake workers and fake recording runs (nothing is compiled)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from graph.registry import default_registry
from graph.plan import prepare
from nodes import warm


def test_every_warm_up_recipe_is_valid_and_small(tmp_path):
    registry = default_registry()
    recipes = list(warm._recipes(tmp_path))
    assert len(recipes) >= 2 and recipes[-1].name == "warm.yaml"
    for path in recipes:
        sets = warm._small(path, registry)
        plan = prepare(path, registry, sets=sets, preset_search=[warm.ROOT / "graphs" / "presets"])
        for step in plan.steps:
            if step.spec.param("size"):
                assert step.params["size"] == warm.SIZE, (path.name, step.id)


def test_the_extra_recipe_takes_the_paths_the_shipped_ones_may_not(tmp_path):
    registry = default_registry()
    path = list(warm._recipes(tmp_path))[-1]
    plan = prepare(path, registry, sets=warm._small(path, registry))
    steps = {(s.spec.type, s.id): (s.params, set(s.inputs)) for s in plan.steps}
    solves = [v for (t, _), v in steps.items() if t == "solve"]
    kinds = {(p["boundary"], p["lambda"] > 0, "mask" in inputs) for p, inputs in solves}
    assert {("free", False, True), ("free", True, True), ("zero", True, True),
            ("zero", False, False), ("free", True, False)} <= kinds
    assert any(t == "bilateral_split" and v[0]["method"] == "direct" for (t, _), v in steps.items())
    assert any(t == "mesh" and v[0]["crop"] == "mask" and v[0]["simplify_mm"] > 0
               for (t, _), v in steps.items())
    assert any(t == "sketch_to_base" for t, _ in steps)


def test_the_exact_sums_are_warmed_in_their_compiled_form(monkeypatch):
    """No 48 px recipe needs more than FEW_TERMS exact terms, so the warm-up calls the filter
    on a whole picture of foreground: the compiled kernel (not the numpy path) must run."""
    from nodes.bilateral import exact

    real, calls = exact.exact_kernel, []

    def spy(*args):
        calls.append(args[5].size)
        return real(*args)

    monkeypatch.setattr(exact, "exact_kernel", spy)
    warm._exact_sums()
    assert calls and calls[0] == warm.SIZE * warm.SIZE


def test_the_solve_s_row_bands_are_warmed(monkeypatch):
    """No 48 px recipe has a grid large enough for row bands, so the warm-up solves a larger
    disc: every banded kernel must run, with separators, on level 0 and a coarser level (else
    a user's first 1024 px solve compiled them, about 10 s)."""
    from nodes.solve import multigrid

    calls = {}
    for name in ("_gs0_forward", "_gs0_backward", "_gs9_bands", "_residual9_bands",
                 "_restrict_bands", "_prolong_bands"):
        real = getattr(multigrid, name)

        def spy(*args, _real=real, _name=name):
            calls.setdefault(_name, []).append(args)
            return _real(*args)

        monkeypatch.setattr(multigrid, name, spy)
    warm._banded_solve()
    assert set(calls) == {"_gs0_forward", "_gs0_backward", "_gs9_bands", "_residual9_bands",
                          "_restrict_bands", "_prolong_bands"}
    assert all(args[2].shape[0] > 0 for args in calls["_gs0_forward"])  # its separators
    assert any(len(args[8]) > 0 for args in calls["_gs9_bands"])  # a level in bands, with
    # separators (the one-band levels run in the same kernel, without a parallel launch)


# -- the list, its recording and the compilation ahead (without compiling anything) -----------

def test_entries_are_a_recipes_list_or_the_union_of_its_node_types():
    from nodes import kernel_list

    def listed(picks):
        out = {}
        for i in picks:
            name, sig, seconds = kernel_list.ENTRIES[i]
            out.setdefault(name, {})[sig] = seconds
        return out

    assert warm.entries() == listed(range(len(kernel_list.ENTRIES)))
    assert warm.entries("demo") == listed(kernel_list.RECIPES["demo"])
    types = sorted(kernel_list.TYPES)[:2]
    union = sorted(set(kernel_list.TYPES[types[0]]) | set(kernel_list.TYPES[types[1]]))
    assert warm.entries("not listed", types) == listed(union)
    assert warm.entries(None, types) == listed(union)
    assert warm.entries("not listed", ["no such type"]) == {}


def test_missing_is_what_the_cache_lacks_of_real_kernels_and_signatures(monkeypatch):
    from nodes import jit, kernel_list

    name, sig, _ = kernel_list.ENTRIES[0]
    cached = set()
    monkeypatch.setattr(jit, "is_cached", lambda k, s: (k.name, jit.signature_text(s)) in cached)
    wanted = {name: {sig: 1.5, "not a signature (": 2.0}, "nodes.nowhere.kernel": {sig: 3.0}}
    assert warm.missing(wanted) == {name: {sig: 1.5}}
    cached.add((name, sig))
    assert warm.missing(wanted) == {}


def test_a_worker_answers_one_line_per_job(monkeypatch, capsys):
    import io

    from nodes import kernel_list

    name = kernel_list.ENTRIES[0][0]
    monkeypatch.setattr("sys.stdin", io.StringIO(f"nodes.nowhere.k\tint64\n{name}\tint64 (\n"))
    assert warm._worker() == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    seconds, who, status = lines[0].split("\t")
    assert float(seconds) >= 0 and who == "nodes.nowhere.k"
    assert status == "failed (LookupError: no kernel nodes.nowhere.k)"
    seconds, who, status = lines[1].split("\t")
    assert who == name and status.startswith("failed (ValueError: not a signature")


FAKE_WORKER = r"""
import os, sys
for line in sys.stdin:
    name, *sigs = line.rstrip("\n").split("\t")
    if name == "die":
        sys.exit(3)
    if name.endswith("slow"):
        import time
        time.sleep(0.5)
    env = os.environ["RELIEF_PRECOMPILE"] + os.environ["RELIEF_BACKGROUND_COMPILE"]
    ok = "ok" if name.startswith("good") and env == "00" else "failed (no)"
    print(f"{len(sigs)}.250\t{name}\t{ok}", flush=True)
"""


def test_compile_ahead_hands_the_longest_jobs_out_first_and_counts_failures(monkeypatch):
    import subprocess
    import sys

    started = []
    real = subprocess.Popen

    def fake(cmd, **kwargs):
        assert cmd == [sys.executable, "-m", "nodes.warm", "--worker"]
        assert kwargs["env"]["PYTHONPATH"].split(os.pathsep)[0] == str(warm.ROOT)
        started.append(kwargs.get("preexec_fn"))
        return real([sys.executable, "-c", FAKE_WORKER], **kwargs)

    monkeypatch.setattr(subprocess, "Popen", fake)
    monkeypatch.setenv("PYTHONPATH", "elsewhere")
    said = []
    wanted = {"good.a": {"s1": 1.0}, "bad.b": {"s1": 5.0, "s2": 1.0}, "good.c": {"s1": 2.0}}
    assert warm.compile_ahead(wanted, jobs=1, say=said.append) == 1
    assert said == ["warm: bad.b: failed (no), 2.2 s", "warm: good.c: ok, 1.2 s",
                    "warm: good.a: ok, 1.2 s"]  # the longest first, seconds to one decimal
    assert started == [None]
    # as many workers as jobs at most; a worker that dies loses its job, counted as failed
    started.clear()
    assert warm.compile_ahead({"die": {"s": 9.0}, "good.x": {"s": 1.0}}, jobs=8) == 1
    assert len(started) == 2
    assert warm.compile_ahead({}, jobs=4) == 0 and len(started) == 2  # nothing: no worker
    # a worker that ends after its last job (its input closed) has not died: the others'
    # answers are still read
    said.clear()
    assert warm.compile_ahead({"good.slow": {"s": 9.0}, "good.b": {"s": 1.0}}, jobs=2,
                              say=said.append) == 0
    assert sorted(said) == ["warm: good.b: ok, 1.2 s", "warm: good.slow: ok, 1.2 s"]


def test_warm_list_compiles_what_is_missing_twice_at_most(monkeypatch, tmp_path):
    calls, marked = [], []
    left = [{"k": {"s": 1.0}}, {"k": {"s": 1.0}}, {}]
    monkeypatch.setattr(warm, "entries", lambda name, types: {"k": {"s": 1.0, "t": 2.0}})
    monkeypatch.setattr(warm, "missing", lambda wanted: left.pop(0) if left else {})
    monkeypatch.setattr(warm, "compile_ahead", lambda todo, jobs, say=None: calls.append(todo)
                        or 7)
    monkeypatch.setattr(warm, "_mark_complete", lambda: marked.append(1))
    assert warm.warm_list() == 7 and len(calls) == 2 and marked == [1]
    left[:] = [{}]
    calls.clear()
    assert warm.warm_list(["demo"]) == 0 and calls == [] and marked == [1]  # named: not marked
    recipe = tmp_path / "r.yaml"
    recipe.write_text("version: 1\nname: mine\nnodes:\n  a: {type: sample}\n"
                      "  b: {type: shade, in: {height: a.height}}\n")
    assert warm._recipe_name(str(recipe)) == ("mine", {"sample", "shade"})
    assert warm._recipe_name("demo") == ("demo", set())
    assert warm._recipe_name(str(tmp_path / "gone.yaml")) == (str(tmp_path / "gone.yaml"), set())


def test_the_record_runs_every_job_and_writes_the_list(monkeypatch, tmp_path, capsys):
    import hashlib
    import json
    import pathlib
    import re
    import subprocess
    import types as pytypes

    (tmp_path / "graphs").mkdir()
    (tmp_path / "nodes").mkdir()
    for name in ("b", "a"):
        (tmp_path / "graphs" / f"{name}.yaml").write_text("")
    monkeypatch.setattr(warm, "ROOT", tmp_path)
    seen = []
    steps = {  # job -> (recipe, steps): kernel k1 met twice, at 0.5 s and 1.25 s
        "a.yaml:small": ("ra", [["sample", [["k1", "int64", 0.5]]]]),
        "a.yaml:full": ("ra", [["sample", [["k1", "int64", 1.25], ["k2", "float64", 0.1]]]]),
        "b.yaml:small": ("rb", [["shade", [["k3", "bool", 0.0]]]]),
        "b.yaml:full": ("rb", []),
        "warm.yaml:small": ("warm", [["solve", [["k2", "float64", 0.3]]]]),
        "exact:bilateral_split": (None, [["bilateral_split", [["k4", "int32", 2.0]]]]),
        "banded:solve": (None, [["solve", [["k5", "int64", 0.2]]]]),
    }

    def run(cmd, **kwargs):
        assert cmd[1:4] == ["-m", "nodes.warm", "--record-one"] and kwargs["cwd"] == tmp_path
        assert kwargs["env"]["RELIEF_PRECOMPILE"] == "0"
        job = cmd[4]
        seen.append(job)
        kind, arg, size = job.split(":", 2)
        key = f"{pathlib.Path(arg).name}:{size}" if kind == "recipe" else f"{arg}:{size}"
        recipe, st = steps[key]
        out = "noise\n" + "RECORD" + json.dumps({"recipe": recipe, "steps": st}) + "\n"
        return pytypes.SimpleNamespace(returncode=0, stdout=out, stderr="")

    monkeypatch.setattr(subprocess, "run", run)
    assert warm._record() == 0
    said = capsys.readouterr().err.splitlines()
    assert len(said) == 7 and all(re.fullmatch(r"record: \S+: \d+\.\d s", ln) for ln in said)
    assert said[-1].startswith("record: call:banded:solve: ")
    g = tmp_path / "graphs"
    assert seen[:4] == [f"recipe:{g / 'a.yaml'}:small", f"recipe:{g / 'a.yaml'}:full",
                        f"recipe:{g / 'b.yaml'}:small", f"recipe:{g / 'b.yaml'}:full"]
    assert seen[4].startswith("recipe:") and seen[4].endswith("warm.yaml:small")
    assert seen[5:] == ["call:exact:bilateral_split", "call:banded:solve"]
    text = (tmp_path / "nodes" / "kernel_list.py").read_text()
    listed = {}
    exec(compile(text, "kernel_list.py", "exec"), listed)
    assert listed["ENTRIES"] == [("k1", "int64", 1.25), ("k2", "float64", 0.3),
                                 ("k3", "bool", 0.0), ("k4", "int32", 2.0), ("k5", "int64", 0.2)]
    assert listed["RECIPES"] == {"ra": [0, 1], "rb": [2], "warm": [1]}
    assert listed["TYPES"] == {"bilateral_split": [3], "sample": [0, 1], "shade": [2],
                               "solve": [1, 4]}
    body = json.dumps([listed["ENTRIES"], listed["RECIPES"], listed["TYPES"]], sort_keys=True)
    assert listed["DIGEST"] == hashlib.sha256(body.encode()).hexdigest()[:16]
    assert listed["__doc__"].startswith("The numba kernel signatures")

    def failing(cmd, **kwargs):
        if cmd[4].endswith("b.yaml:full"):
            return pytypes.SimpleNamespace(returncode=1, stdout="", stderr="boom")
        return run(cmd, **kwargs)

    monkeypatch.setattr(subprocess, "run", failing)  # a job that fails stops the record,
    (tmp_path / "nodes" / "kernel_list.py").write_text("old")  # and the list is left as it was
    assert warm._record() == 1
    assert (tmp_path / "nodes" / "kernel_list.py").read_text() == "old"
    assert capsys.readouterr().err.splitlines()[-2:] == [
        f"record: recipe:{g / 'b.yaml'}:full: failed", "boom"]


def test_the_completion_marker_holds_the_stamp(monkeypatch, tmp_path):
    marker = tmp_path / "numba" / "relief-kernels-complete.txt"
    monkeypatch.setattr(warm, "_marker", lambda: marker)
    assert not warm._complete()
    warm._mark_complete()
    assert marker.read_text() == warm._stamp() and warm._complete()
    assert list(marker.parent.iterdir()) == [marker]  # no temporary file left
    marker.write_text(warm._stamp() + "x")
    assert not warm._complete()
    stamp = warm._stamp().splitlines()
    assert "nodes/warm.py:" in "\n".join(stamp) and len(stamp) > 3
    monkeypatch.setattr(warm, "_marker", lambda: None)
    warm._mark_complete()
    assert not warm._complete() and warm._lock_path() is None


def test_a_run_compiles_what_it_needs_before_its_first_step(monkeypatch):
    import types as pytypes

    from nodes import kernel_list

    calls = []
    monkeypatch.setattr(warm, "missing", lambda wanted: calls.append(("missing", wanted))
                        or {"k": {"s": 1.0}})
    monkeypatch.setattr(warm, "compile_ahead", lambda todo: calls.append(("compile", todo)))
    monkeypatch.setattr(warm, "_stop_background", lambda: calls.append(("stop",)))
    monkeypatch.setattr(warm, "_background_later", lambda: calls.append(("later",)))
    complete = [False]
    monkeypatch.setattr(warm, "_complete", lambda: complete[0])
    kind = sorted(kernel_list.TYPES)[0]
    step = pytypes.SimpleNamespace(spec=pytypes.SimpleNamespace(type=kind))
    plan = pytypes.SimpleNamespace(recipe=pytypes.SimpleNamespace(name="demo"))
    monkeypatch.setenv(warm.PRECOMPILE_ENV, "1")
    warm.prepare_kernels(plan, [step])
    assert calls == [("missing", warm.entries("demo")), ("stop",),
                     ("compile", {"k": {"s": 1.0}}), ("later",)]
    calls.clear()
    plan.recipe.name = "not listed"
    warm.prepare_kernels(plan, [step])
    assert calls[0] == ("missing", warm.entries(None, {kind}))
    calls.clear()
    complete[0] = True
    warm.prepare_kernels(plan, [step])
    assert calls == []
    complete[0] = False
    other = pytypes.SimpleNamespace(spec=pytypes.SimpleNamespace(type="no kernels here"))
    warm.prepare_kernels(plan, [other])
    assert calls == []
    monkeypatch.setenv(warm.PRECOMPILE_ENV, "0")
    warm.prepare_kernels(plan, [step])
    assert calls == []


def test_the_background_compilation_starts_detached_and_is_stopped_by_its_lock(monkeypatch,
                                                                               tmp_path):
    import fcntl
    import signal
    import subprocess
    import sys

    got = []
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, **kw: got.append((cmd, kw)))
    monkeypatch.delenv("PYTHONPATH", raising=False)
    warm._spawn_background()
    (cmd, kw), = got
    assert cmd == [sys.executable, "-m", "nodes.warm", "--background"]
    assert kw["start_new_session"] and kw["env"]["PYTHONPATH"] == str(warm.ROOT)
    assert kw["env"][warm.PRECOMPILE_ENV] == "0" and kw["env"][warm.BACKGROUND_ENV] == "0"
    lock = tmp_path / "relief-kernels.lock"
    monkeypatch.setattr(warm, "_lock_path", lambda: lock)
    killed = []
    monkeypatch.setattr("os.kill", lambda pid, sig: killed.append((pid, sig)))
    warm._stop_background()  # no lock file: nothing
    lock.write_text("4242")
    warm._stop_background()  # nobody holds it: nothing
    with open(lock, "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        warm._stop_background()
        lock.write_text("")
        warm._stop_background()  # held, but no process named
    assert killed == [(4242, signal.SIGTERM)]


def test_main_dispatches_its_modes(monkeypatch):
    seen = []
    for mode in ("_worker", "_background", "_record"):
        monkeypatch.setattr(warm, mode, lambda mode=mode: seen.append(mode) or 5)
    monkeypatch.setattr(warm, "_record_one", lambda job: seen.append(job) or 6)
    assert warm.main(["--worker"]) == 5 and warm.main(["--background"]) == 5
    assert warm.main(["--record"]) == 5 and warm.main(["--record-one", "j"]) == 6
    assert seen == ["_worker", "_background", "_record", "j"]
    monkeypatch.setattr(warm, "_stop_background", lambda: seen.append("stop"))
    monkeypatch.setattr(warm, "warm_list", lambda recipes, jobs, say: seen.append(
        (recipes, jobs)) or 2)
    monkeypatch.setattr(warm, "warm", lambda: seen.append("48"))
    assert warm.main(["demo", "--jobs", "3"]) == 0
    assert seen[-2:] == ["stop", (["demo"], 3)]
    assert warm.main(["--recipes-at-48"]) == 0 and seen[-1] == "48"


# -- the lazy kernels the list names (nodes/jit.py) ---------------------------------------------

def test_lazy_kernels_keep_their_function_and_options_until_called(monkeypatch):
    from nodes import jit

    monkeypatch.setattr(jit, "KERNELS", list(jit.KERNELS))

    def twice(x):
        """Two times x."""
        return 2 * x

    bare = jit.njit(twice)
    assert isinstance(bare, jit.LazyKernel) and bare.options == {} and bare.py_func is twice
    assert bare.__name__ == "twice" and bare.__doc__ == "Two times x."
    assert bare.name == f"{__name__}.{twice.__qualname__}" and jit.KERNELS[-1] is bare
    opts = jit.njit(cache=False, fastmath=True)(twice)
    assert opts.options == {"cache": False, "fastmath": True} and jit.signatures(opts) == []
    assert list(jit.prange(1, 7, 2)) == [1, 3, 5]  # a plain range outside a kernel
    # a compiled kernel (a stand-in for numba's dispatcher: no compilation here)
    compiled = []

    class Dispatcher:
        overloads = {("int64",): "code"}
        signatures = [("int64",)]

        def compile(self, sig):
            compiled.append(sig)

        def __call__(self, *args):
            return 2 * args[0]

    bare._compiled, bare._ready = Dispatcher(), True
    jit.compile_signature(bare, ["float32"])
    assert compiled == [("float32",)] and jit.signatures(bare) == [("int64",)]
    assert jit.is_cached(bare, ["int64"])  # compiled in this process
    assert not jit.is_cached(bare, ["float32"])  # no cache index to read: cannot tell
    assert bare(21) == 42
    assert jit.threads() >= 1


def test_kernels_are_found_by_name_and_signatures_read_back():
    from numba.core import types

    from nodes import jit

    k = jit.kernel("nodes.blur.pass_rows")
    assert isinstance(k, jit.LazyKernel) and k.name == "nodes.blur.pass_rows"
    assert jit.kernel("nodes.blur.no_such_kernel") is None
    assert jit.kernel("nodes.no_such_module.kernel") is None
    sig = (types.int64, types.Array(types.float32, 2, "C", readonly=True))
    text = jit.signature_text(sig)
    assert text == "int64, Array(float32, 2, 'C', True, aligned=True)"
    assert jit.parse_signature(text) == sig
    for bad in ("int64 +", "3", "__import__('os')", "int64, 'x'"):
        with pytest.raises(ValueError, match="not a signature"):
            jit.parse_signature(bad)
    a = np.zeros(3)
    view = jit.readonly(a)
    assert not view.flags.writeable and a.flags.writeable and view.base is a


def test_the_exact_sums_check_that_they_reach_the_compiled_form(monkeypatch):
    """Every pixel of the 48 px picture has a window of 2 ceil(3 sigma_c) + 1 = 19 px a side:
    the sums are taken in compiled form only past FEW_TERMS terms, which the warm-up checks."""
    import math

    from nodes import bilateral

    terms = warm.SIZE ** 2 * (2 * math.ceil(3 * 3.0) + 1) ** 2
    calls = []
    monkeypatch.setattr(bilateral, "bilateral_filter", lambda *a, **k: calls.append((a, k)))
    monkeypatch.setattr(bilateral, "FEW_TERMS", terms - 1)
    warm._exact_sums()
    (args, kw), = calls
    assert args[0].shape == (warm.SIZE, warm.SIZE, 3) and args[0].dtype == np.float32
    assert (args[0][..., 2] == 1).all() and args[1:] == (3.0, 0.9) and kw == {"method": "direct"}
    monkeypatch.setattr(bilateral, "FEW_TERMS", terms)
    with pytest.raises(AssertionError):
        warm._exact_sums()


def test_the_background_compilation_takes_the_lock_compiles_and_marks(monkeypatch, tmp_path):
    from nodes import jit

    lock = tmp_path / "numba" / "relief-kernels.lock"
    monkeypatch.setattr(warm, "_lock_path", lambda: lock)
    niced, compiled, marked = [], [], []
    monkeypatch.setattr("os.nice", niced.append)
    left = [{"k1": {"s1": 1.0}, "k2": {"s2": 5.0, "s3": 1.0}}, {}]
    monkeypatch.setattr(warm, "missing", lambda wanted: left.pop(0))
    monkeypatch.setattr(jit, "kernel", lambda name: name)
    monkeypatch.setattr(jit, "parse_signature", lambda text: text)

    def compile_signature(k, sig):
        compiled.append((k, sig))
        if sig == "s3":
            raise RuntimeError("left to its first call")

    monkeypatch.setattr(jit, "compile_signature", compile_signature)
    monkeypatch.setattr(warm, "_mark_complete", lambda: marked.append(1))
    assert warm._background() == 0
    assert lock.read_text() == str(os.getpid()) and niced == [19]
    assert compiled == [("k2", "s2"), ("k2", "s3"), ("k1", "s1")]  # the longest first
    assert marked == [1]
    monkeypatch.setattr(warm, "_lock_path", lambda: None)
    assert warm._background() == 0 and niced == [19]
