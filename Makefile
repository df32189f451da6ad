# The two commands a user needs: `make demo` and `make test`. Each one creates the
# virtual environment when it is absent and installs the project into it first.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
WARM   := $(VENV)/.warm
# the files that hold numba kernels: when one changes, its kernels are compiled again
KERNEL_SOURCES := $(shell grep -rl --include='*.py' -e njit -e jit_kernels nodes)

.PHONY: demo test fuzz bench mutate gallery gallery-check docs clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

# The last install step: the project's bytecode and every numba kernel compiled once (each
# shipped recipe run at a small size), so that the first run loads them instead of compiling.
$(WARM): $(STAMP) $(KERNEL_SOURCES)
	$(PY) -m compileall -q graph nodes cli.py
	$(PY) -m nodes.warm
	touch $(WARM)

demo: $(WARM)
	$(VENV)/bin/relief run graphs/demo.yaml --out out/demo --sheet out/demo/sheet.png

test: $(WARM)
	$(PY) -m pytest -q -p no:cacheprovider

bench: $(WARM)
	$(PY) bench/run_all.py

# The property-based fuzz tests of tests/graph/test_fuzz.py at length (`make test` runs a
# short, fixed sample): FUZZ_EXAMPLES random examples per property.
FUZZ_EXAMPLES ?= 2000
fuzz: $(STAMP)
	RELIEF_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest -q -p no:cacheprovider tests/graph/test_fuzz.py

# The mutation sample (slow, so not part of `make bench`): kill rate per module of a sample of
# mutants of every module, seeded by the date unless MUTATE_ARGS="--seed N", in
# bench/results/mutation.md and bench/RESULTS.md.
mutate: $(STAMP)
	$(PY) bench/mutate.py $(MUTATE_ARGS)

gallery: $(WARM)
	$(PY) docs/make_gallery.py

gallery-check: $(STAMP)
	$(PY) docs/make_gallery.py --check

# The documentation site (MkDocs, Material theme) into site/; the node reference is generated
# from the node declarations while it builds (docs/build_hooks.py).
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --site-dir site

clean:
	rm -rf out .pytest_cache
