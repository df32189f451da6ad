# The two commands a user needs: `make demo` and `make test`. Each one creates the
# virtual environment when it is absent and installs the project into it first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEV    := $(VENV)/.installed-dev
WARM   := $(VENV)/.warm
# the files that hold numba kernels: when one changes, its kernels are compiled again
KERNEL_SOURCES := $(shell grep -rl --include='*.py' -e njit -e jit_kernels nodes)

.PHONY: demo test fuzz bench mutate gallery gallery-check docs kernels clean blender-extension \
	test-blender

# Python writes the bytecode of what it imports, once: with PYTHONDONTWRITEBYTECODE set in the
# caller's environment, a venv installed --no-compile would compile numpy's, scipy's and numba's
# modules again in every process (twice the time of a cached run, docs/choices.md)
unexport PYTHONDONTWRITEBYTECODE

# the project and what it needs to run (--no-compile: the bytecode of the modules a run imports
# is written when they are first imported, instead of every installed module's now: half the time)
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --no-compile -e .
	touch $(STAMP)

# and what the tests and benchmarks need, in one pip run where the venv is new
$(DEV): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --no-compile -e '.[test,bench]'
	touch $(STAMP) $(DEV)

# Every numba kernel the shipped recipes call, compiled once in parallel worker processes
# (nodes/warm.py), and the project's bytecode, so that runs and tests load them.
$(WARM): $(DEV) $(KERNEL_SOURCES)
	$(PY) -m compileall -q graph nodes cli.py
	$(PY) -m nodes.warm
	touch $(WARM)

# The demo compiles only its own kernels, in parallel, at its start (nodes/warm.py); the
# rest are compiled in the background afterwards, or by `make test`.
demo: $(STAMP)
	$(VENV)/bin/relief run graphs/demo.yaml --out out/demo --sheet out/demo/sheet.png

# The suite on every core, in at most 4 worker processes (pytest-xdist; `make test TEST_JOBS=1`
# for one): many tests start processes, browsers or Dask workers of their own. --dist loadfile:
# each test file runs whole on one worker, so its module-scoped fixtures (a sequential
# reference sweep, the docs site, a cached demo run) are made once: measured ~7% less CPU time
# than load or worksteal, for the same wall clock within noise.
TEST_JOBS ?= $(shell $(PYTHON) -c "import os; print(min(4, len(os.sched_getaffinity(0)) \
	if hasattr(os, 'sched_getaffinity') else os.cpu_count() or 1))")

test: $(WARM)
	$(PY) -m pytest -q -p no:cacheprovider -n $(TEST_JOBS) --dist loadfile

bench: $(WARM)
	$(PY) bench/run_all.py

# The list of kernel signatures that the warm-up compiles (nodes/kernel_list.py), written
# again from the shipped recipes: after a change of what a kernel is called with.
kernels: $(STAMP)
	$(PY) -m nodes.warm --record

# The property-based fuzz tests of tests/graph/test_fuzz.py at length (`make test` runs a
# short, fixed sample): FUZZ_EXAMPLES random examples per property.
FUZZ_EXAMPLES ?= 2000
fuzz: $(DEV)
	RELIEF_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest -q -p no:cacheprovider tests/graph/test_fuzz.py

# The mutation sample (slow, so not part of `make bench`): kill rate per module of a sample of
# mutants of every module, seeded by the date unless MUTATE_ARGS="--seed N", in
# bench/results/mutation.md and bench/RESULTS.md.
mutate: $(DEV)
	$(PY) bench/mutate.py $(MUTATE_ARGS)

gallery: $(WARM)
	$(PY) docs/make_gallery.py

gallery-check: $(STAMP)
	$(PY) docs/make_gallery.py --check

# The documentation site (MkDocs, Material theme) into site/; the node reference is generated
# from the node declarations while it builds (docs/build_hooks.py).
docs: $(DEV)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --site-dir site

# The Blender extension (docs/blender.md): the installable zip of blender/, as Blender's
# `blender --command extension build` makes it (the folder's files at the archive's root, less
# __pycache__/, hidden files and zips), written with Python's zipfile: no Blender needed.
BLENDER_VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' blender/blender_manifest.toml)
BLENDER_ZIP := dist/reliefgraph-$(BLENDER_VERSION).zip
BLENDER_VENV := .venv-blender
BLENDER_STAMP := $(BLENDER_VENV)/.installed
# Blender as a Python module (PyPI's bpy, built for one Python minor version: 4.5 is for 3.11)
BPY ?= bpy==4.5.*

define BLENDER_ZIP_PY
import os, pathlib, sys, zipfile
src, dest = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
def kept(p):
    rel = p.relative_to(src).parts
    return p.is_file() and "__pycache__" not in rel and not any(part.startswith(".") for part in rel) \
        and not (len(rel) == 1 and p.suffix == ".zip")
dest.parent.mkdir(parents=True, exist_ok=True)
tmp = dest.with_name("." + dest.name)
with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
    for p in sorted(filter(kept, src.rglob("*"))):
        z.write(p, p.relative_to(src).as_posix())
os.replace(tmp, dest)
print(f"built {dest}")
endef
export BLENDER_ZIP_PY

$(BLENDER_ZIP): $(shell find blender -type f -not -path '*/__pycache__/*')
	$(PYTHON) -c "$$BLENDER_ZIP_PY" blender $@

blender-extension: $(BLENDER_ZIP)

$(BLENDER_STAMP):
	test -x $(BLENDER_VENV)/bin/python || $(PYTHON) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(BLENDER_VENV)/bin/python -m pip install --quiet '$(BPY)' 'pytest>=7.4'
	touch $(BLENDER_STAMP)

# The extension's tests: its pure parts against the engine in .venv, then Blender itself
# (bpy, headless, in .venv-blender) installing the built zip and driving .venv/bin/relief.
test-blender: $(WARM) $(BLENDER_STAMP) $(BLENDER_ZIP)
	RELIEF_BLENDER_TESTS=1 $(PY) -m pytest -q -p no:cacheprovider tests/blender
	RELIEF_BLENDER_TESTS=1 RELIEF_BLENDER_ZIP=$(BLENDER_ZIP) $(BLENDER_VENV)/bin/python -m pytest -q -p no:cacheprovider tests/blender

clean:
	rm -rf out .pytest_cache
