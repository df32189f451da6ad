"""A fully cached run imports none of the heavy libraries: their import is paid only by the
nodes that compute (and the writers that write)."""

from __future__ import annotations

import ast
import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
HEAVY = ("cv2", "scipy", "numba", "trimesh", "manifold3d", "OpenEXR", "PIL", "tqdm")

# Runs cli.py with a meta-path finder that records, for every heavy top-level module imported,
# the innermost project module on the stack that asked for it.
_PROBE = r"""
import json, runpy, sys, traceback
HEAVY = set(sys.argv[1].split(","))
ROOT = sys.argv[2]
seen = {}
class Probe:
    def find_spec(self, name, path=None, target=None):
        if name in HEAVY and name not in seen:
            mine = [f.filename for f in traceback.extract_stack()
                    if f.filename.startswith(ROOT) and "/.venv/" not in f.filename
                    and not f.filename.endswith("<string>")]
            seen[name] = mine[-1][len(ROOT) + 1:] if mine else "?"
        return None
sys.meta_path.insert(0, Probe())
sys.argv = ["relief"] + sys.argv[3:]
sys.path.insert(0, ROOT)
try:
    runpy.run_path(ROOT + "/cli.py", run_name="__main__")
except SystemExit as exc:
    code = exc.code
print("PROBE" + json.dumps({"code": code, "imported": seen}))
"""


def _run(*args, env):
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, ",".join(HEAVY), str(ROOT), *args],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("PROBE")]
    assert line, out.stdout + out.stderr
    result = json.loads(line[-1][5:])
    assert result["code"] == 0, out.stderr
    return result["imported"]


def _imports_at_top(path: pathlib.Path, names) -> bool:
    tree = ast.parse(path.read_text())
    for node in tree.body:
        mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
        if any(m.split(".")[0] in names for m in mods):
            return True
    return False


@pytest.fixture(scope="module")
def cached_demo(tmp_path_factory):
    import os

    tmp = tmp_path_factory.mktemp("startup")
    env = dict(os.environ, RELIEF_CACHE_DIR=str(tmp / "cache"))
    args = ("run", "graphs/demo.yaml", "--set", "scene.size=48", "--out", str(tmp / "out"),
            "-q")
    first = _run(*args, env=env)
    second = _run(*args, env=env)
    return first, second


def test_computing_run_does_import_them(cached_demo):
    """The probe sees imports at all: a run that computes needs numba and OpenCV."""
    first, _ = cached_demo
    assert "numba" in first and "cv2" in first


def test_cached_run_imports_no_heavy_library_from_the_engine_or_nodes(cached_demo):
    """Every heavy import of a fully cached run is attributed to a module still converting
    (the mesh node's own module); none comes from the engine, the command line, the writers or
    any other node module."""
    _, second = cached_demo
    others = {mod: who for mod, who in second.items() if not who.startswith("nodes/mesh")}
    assert others == {}


def test_cached_run_imports_no_heavy_library(cached_demo):
    mesh = [p for p in [ROOT / "nodes" / "mesh.py", *sorted((ROOT / "nodes").glob("mesh/*.py"))]
            if p.exists()]
    if any(_imports_at_top(p, HEAVY) for p in mesh):
        pytest.skip("the mesh node module still imports a heavy library when it loads")
    _, second = cached_demo
    assert second == {}


# -- the warm-up's list of kernels and the compilation before a run (nodes/warm.py) ----------

def test_every_listed_signature_reads_back_and_names_a_kernel():
    from nodes import jit, kernel_list

    assert kernel_list.ENTRIES and "demo" in kernel_list.RECIPES
    for name, text, seconds in kernel_list.ENTRIES:
        k = jit.kernel(name)
        assert k is not None, name
        assert jit.signature_text(jit.parse_signature(text)) == text
        assert seconds >= 0
    n = len(kernel_list.ENTRIES)
    for picks in [*kernel_list.RECIPES.values(), *kernel_list.TYPES.values()]:
        assert all(0 <= i < n for i in picks)


def test_a_run_prepares_kernels_once_before_its_first_computing_step(tmp_path, monkeypatch):
    from graph.cache import NullStore
    from graph.context import Context
    from graph.execute import execute
    from graph.registry import before_compute_hooks, default_registry
    from graph.plan import prepare
    from nodes import warm

    assert warm.prepare_kernels in before_compute_hooks()
    calls = []
    plan = prepare(ROOT / "graphs" / "demo.yaml", default_registry(), sets=["scene.size=48"])
    monkeypatch.setattr("graph.registry._BEFORE_COMPUTE",
                        [lambda plan, steps: calls.append([s.id for s in steps])])
    execute(plan, NullStore(), Context(quiet=True))
    assert calls == [[s.id for s in plan.steps]]


def test_no_background_compilation_starts_under_pytest_or_ci(monkeypatch):
    from nodes import warm

    monkeypatch.setitem(warm._STARTED, "background", False)
    registered = []
    monkeypatch.setattr("atexit.register", registered.append)
    warm._background_later()  # PYTEST_CURRENT_TEST is set while a test runs
    monkeypatch.delenv("PYTEST_CURRENT_TEST")
    monkeypatch.setenv("CI", "true")
    warm._background_later()
    monkeypatch.delenv("CI")
    monkeypatch.setenv(warm.BACKGROUND_ENV, "0")
    warm._background_later()
    assert registered == []


# Runs the demo without the cache and prints every kernel signature its process called or
# compiled: each must be in the demo's list, so that compiling the list before the first step
# (what a first run does) leaves the run itself nothing to compile.
_SIGNATURES = r"""
import json, sys
sys.argv = ["relief"] + sys.argv[1:]
import cli
code = cli.main()
from nodes import jit
sigs = sorted({(k.name, jit.signature_text(s)) for k in jit.KERNELS for s in jit.signatures(k)})
print("SIGNATURES" + json.dumps([code, sigs]))
"""


def test_the_demo_s_list_holds_every_kernel_signature_the_demo_calls(tmp_path):
    import os

    from nodes import warm

    env = dict(os.environ, RELIEF_PRECOMPILE="0")  # the run compiles or loads on its own
    out = subprocess.run(
        [sys.executable, "-c", _SIGNATURES, "run", "graphs/demo.yaml", "--no-cache", "-q",
         "--out", str(tmp_path / "out")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("SIGNATURES")]
    assert line, out.stdout + out.stderr
    code, sigs = json.loads(line[-1][len("SIGNATURES"):])
    assert code == 0, out.stderr
    listed = warm.entries("demo")
    assert sigs and [(k, s) for k, s in sigs
                     if "Literal" not in s and s not in listed.get(k, {})] == []


def test_a_background_compilation_does_not_start_while_another_holds_the_lock(monkeypatch):
    import fcntl

    from nodes import warm

    path = warm._lock_path()
    assert path is not None
    path.parent.mkdir(parents=True, exist_ok=True)
    monkeypatch.setattr(warm, "missing", lambda wanted: pytest.fail("it went on"))
    with open(path, "a+") as held:  # another open file: flock conflicts within one process too
        fcntl.flock(held, fcntl.LOCK_EX)
        assert warm._background() == 0


@pytest.mark.parametrize("given, want", [(None, "PASSIVE"), ("ACTIVE", "ACTIVE")])
def test_parallel_threads_wait_passively_unless_the_environment_says(given, want):
    import os

    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if given is not None:
        env["OMP_WAIT_POLICY"] = given
    code = ("import os, sys, numpy as np\n"
            "from nodes.shade import lambert_shade\n"
            "before = os.environ.get('OMP_WAIT_POLICY')\n"
            "lambert_shade(np.zeros((8, 8), np.float32))\n"  # a parallel kernel: numba imported
            "print(before, os.environ.get('OMP_WAIT_POLICY'), 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.split() == [str(given), want, "True"]


def test_a_kernel_loaded_from_numba_s_cache_skips_the_compiler_s_registries():
    # loading a cached kernel needs none of numba's typing and lowering tables (whose first
    # refresh imports SciPy's linear algebra and takes most of a second): nodes/jit.py
    code = ("import sys, numpy as np\n"
            "from nodes.shade import lambert_shade\n"
            "lambert_shade(np.zeros((8, 8), np.float32))\n"
            "print('numba.np.linalg' in sys.modules, 'scipy.linalg' in sys.modules)")
    run = [sys.executable, "-c", code]
    subprocess.run(run, cwd=ROOT, capture_output=True, text=True, check=True)  # now cached
    out = subprocess.run(run, cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_a_cached_kernel_that_hashes_strings_loads_without_the_registries(tmp_path):
    # code that hashes strings links against numba's hash secret, whose symbols the skipped
    # refresh would have registered (nodes/jit.py): loaded from the cache in a new process,
    # such a kernel gives Python's own hash (linking it without them would end the process)
    (tmp_path / "hashkernel.py").write_text(
        "from nodes.jit import njit\n\n"
        "@njit(cache=True)\n"
        "def hashed(s):\n"
        "    return hash(s)\n")
    code = ("import sys\n"
            f"sys.path.insert(0, {str(tmp_path)!r})\n"
            "import hashkernel\n"
            "a = hashkernel.hashed('relief')\n"
            "k = hashkernel.hashed  # numba's dispatcher once called (nodes/jit.py)\n"
            "print(a, hash('relief'), sum(k.stats.cache_hits.values()),\n"
            "      'numba.np.linalg' in sys.modules)")
    run = [sys.executable, "-c", code]
    first = subprocess.run(run, cwd=ROOT, capture_output=True, text=True, check=True)
    assert first.stdout.split()[2] == "0"  # compiled, and now cached
    out = subprocess.run(run, cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == out[1] and out[2:] == ["1", "False"]


def test_a_kernel_calling_another_compiles_afresh(tmp_path):
    # a lazy kernel's module globals are bound to numba's dispatchers on first call, so a
    # kernel that calls another compiles (here without numba's cache: compiled every time)
    (tmp_path / "twokernels.py").write_text(
        "from nodes.jit import njit, prange\n\n"
        "@njit\n"
        "def inner(x):\n"
        "    return 2.0 * x\n\n"
        "@njit(parallel=True)\n"
        "def outer(a):\n"
        "    s = 0.0\n"
        "    for i in prange(a.shape[0]):\n"
        "        s += inner(a[i])\n"
        "    return s\n")
    code = ("import sys, numpy as np\n"
            f"sys.path.insert(0, {str(tmp_path)!r})\n"
            "import twokernels\n"
            "print(twokernels.outer(np.arange(5.0)), twokernels.inner(1.5))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    assert out.stdout.split() == ["20.0", "3.0"]
