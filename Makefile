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

.PHONY: demo test fuzz bench mutate gallery gallery-check readme kernels clean

# the project and what it needs to run (--no-compile: the bytecode of the modules a run imports
# is written when they are first imported, instead of every installed module's now: half the time)
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --no-compile -e .
	touch $(STAMP)

# and what the tests and benchmarks need
$(DEV): $(STAMP)
	$(PY) -m pip install --quiet --no-compile -e '.[test,bench]'
	touch $(DEV)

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

test: $(WARM)
	$(PY) -m pytest -q -p no:cacheprovider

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

# The mutation sample (slow, so not part of `make bench`): kill rate per module of a fixed-seed
# sample of mutants, in bench/results/mutation.md and bench/RESULTS.md.
mutate: $(DEV)
	$(PY) bench/mutate.py $(MUTATE_ARGS)

gallery: $(WARM)
	$(PY) docs/make_gallery.py

gallery-check: $(STAMP)
	$(PY) docs/make_gallery.py --check

readme: $(STAMP)
	$(PY) docs/update_readme.py

clean:
	rm -rf out .pytest_cache
