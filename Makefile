# jaxpbr developer entry points; `make help` lists them. Needs only Python >= 3.11
# (python3, or PYTHON=...) and make: the first target run creates .venv from
# pyproject.toml and later runs reuse it until pyproject.toml changes.

SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help
# `make test` runs its stages in the order listed, also under `make -j`.
.NOTPARALLEL:

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# Touched after a successful install; older than pyproject.toml means reinstall.
STAMP := $(VENV)/.installed
PYTEST := $(BIN)/python -m pytest
# Extra arguments for the pytest stages, e.g. `make unit PYTEST_ARGS='-k ggx -x'`.
PYTEST_ARGS ?=
# pytest-xdist workers for the CPU suite stages (auto: one per core), and how tests
# are handed to them: worksteal lets an idle worker take queued tests from a busy
# one, so the stage does not end with one worker alone on a tail of long
# (compile-bound) tests, as the default round-robin hand-out can.
PYTEST_WORKERS ?= auto
PYTEST_DIST ?= worksteal
# The CPU suite runs on the CPU backend even on a machine with a GPU; the gpu-marked
# tests then skip, and `make test-gpu` runs them on the default backend.
# The test stages share JAX's persistent compilation cache (programs that took
# >= 0.5 s to compile), so that a program compiled by one xdist worker, or by the
# unit stage, is loaded rather than compiled again by the other worker, the
# doctests and the notebooks. A clean checkout starts empty; `make clean` empties it.
JAX_CACHE ?= $(CURDIR)/.cache/jax
# The test stages compile with XLA's backend (LLVM) optimisation level 0 and XLA's
# older (non-MLIR) fusion emitters: the suite is compile-bound (small inputs). Level
# 0 cut its time by 15-25 % on the 2-core CI machine; the older emitters then halve
# what is left of XLA's compile time (375 -> 169 s of compilation on four
# compile-heavy modules, 347 -> 215 s wall; also on JAX 0.8.0). XLA CPU does no
# fast-math at any setting; results differ from the default's by float32 rounding
# (operation order), which only ill-conditioned quantities show (a tiny light's
# fetch point, see tests/test_ltc_texture.py). Users and benchmarks keep the
# defaults (for them the older emitters are no gain: the demo render compiles in
# about the same time and the prefilter runs 2x slower); tests/_optimized.py
# compiles the few execution-bound references with them; `make unit
# TEST_XLA_FLAGS=` runs the suite with them too.
TEST_XLA_FLAGS ?= --xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false
CPU := JAX_PLATFORMS=cpu JAX_COMPILATION_CACHE_DIR=$(JAX_CACHE) \
	JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0.5 XLA_FLAGS="$(TEST_XLA_FLAGS)"
# Directories that do not exist yet (git keeps no empty ones) are left out.
LINT_PATHS := $(wildcard jaxpbr tests benchmarks notebooks scripts)
SITE_DIR ?= site
BENCHMARKS ?= $(wildcard benchmarks/bench_*.py)

.PHONY: help venv demo test suite test-fast test-shared-data test-jax-min test-jax-min-full test-gpu lint format \
	types unit doctest notebooks notebooks-sync docs bench clean distclean

help: ## List the targets.
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | expand -t 18

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test,docs]'
	touch $@

venv: $(STAMP) ## Create or update .venv from pyproject.toml.

demo: $(STAMP) ## Render the bundled glTF scene (IBL, shadowed sun and spot) and the sphere charts into out/.
	mkdir -p out
	$(BIN)/python -m jaxpbr render --size 1280x720 -o out/demo_scene.png
	$(BIN)/python -m jaxpbr.demo --output out/spheres.png

test: lint types suite docs ## Lint, types, CPU tests, doctests, notebooks, docs: CI's main stage (.ci/run).

lint: $(STAMP) ## ruff check and ruff format --check.
	$(BIN)/ruff check $(LINT_PATHS)
	$(BIN)/ruff format --check $(LINT_PATHS)

format: $(STAMP) ## Apply ruff's fixes and formatting.
	$(BIN)/ruff check --fix $(LINT_PATHS)
	$(BIN)/ruff format $(LINT_PATHS)

types: $(STAMP) ## mypy on jaxpbr/ ([tool.mypy] in pyproject.toml).
	$(BIN)/mypy

unit: $(STAMP) ## The CPU test suite, slow tests included (no notebooks).
	$(CPU) $(PYTEST) -n $(PYTEST_WORKERS) --dist $(PYTEST_DIST) -m "not notebooks" $(PYTEST_ARGS)

# The three pytest stages in one session: one start-up and collection instead of
# three, and no stage ends with one worker alone on its last long test while the
# other idles (tests/conftest.py also hands out the longest modules first).
suite: $(STAMP) ## unit, doctest and notebooks in one pytest session (what `make test` runs).
	$(CPU) $(PYTEST) -n $(PYTEST_WORKERS) --dist $(PYTEST_DIST) --doctest-modules jaxpbr tests $(PYTEST_ARGS)

test-fast: $(STAMP) ## The CPU test suite without slow tests, for the edit loop.
	$(CPU) $(PYTEST) -n $(PYTEST_WORKERS) --dist $(PYTEST_DIST) -m "not slow and not notebooks" $(PYTEST_ARGS)

# The large test data lives outside the repository: $JAXPBR_SHARED_DATA, else
# ../shared/data (tests/_shared_data.py). Without it, the tests that need it skip,
# naming what is missing, and the notebooks fall back to the package's data.
test-shared-data: $(STAMP) ## The shared_data-marked tests (the data in $JAXPBR_SHARED_DATA or ../shared/data).
	$(CPU) $(PYTEST) -n $(PYTEST_WORKERS) --dist $(PYTEST_DIST) -m shared_data $(PYTEST_ARGS)

# The lower end of the supported JAX range (pyproject.toml), in a venv of its own.
JAX_MIN ?= 0.8.0
VENV_MIN ?= .venv-jax-min
STAMP_MIN := $(VENV_MIN)/.installed

$(STAMP_MIN): pyproject.toml
	test -x $(VENV_MIN)/bin/python || $(PYTHON) -m venv $(VENV_MIN)
	$(VENV_MIN)/bin/python -m pip install --disable-pip-version-check \
		-e '.[test]' 'jax==$(JAX_MIN)' 'jaxlib==$(JAX_MIN)'
	touch $@

# On the oldest JAX, CI (.ci/run) runs `test-jax-min-full`: the CPU tests and
# doctests, notebooks left out. `test-jax-min` is its quick part for a local check:
# every public function once (the doctests: each has an example with a real
# number) and the convention checks, which import every module.
test-jax-min: $(STAMP_MIN) ## Doctests and convention checks on the oldest supported JAX.
	$(VENV_MIN)/bin/python -c 'import jax; assert jax.__version__ == "$(JAX_MIN)", jax.__version__'
	$(CPU) JAX_NUMPY_RANK_PROMOTION=raise $(VENV_MIN)/bin/python -m pytest -n $(PYTEST_WORKERS) --dist $(PYTEST_DIST) \
		--doctest-modules jaxpbr tests/test_conventions.py $(PYTEST_ARGS)

test-jax-min-full: $(STAMP_MIN) ## The CPU tests and doctests (no notebooks) on the oldest supported JAX.
	$(VENV_MIN)/bin/python -c 'import jax; assert jax.__version__ == "$(JAX_MIN)", jax.__version__'
	$(CPU) $(VENV_MIN)/bin/python -m pytest -n $(PYTEST_WORKERS) --dist $(PYTEST_DIST) -m "not notebooks" \
		--doctest-modules jaxpbr tests $(PYTEST_ARGS)

test-gpu: $(STAMP) ## The gpu-marked tests on the default backend.
	$(PYTEST) -m gpu $(PYTEST_ARGS)

doctest: $(STAMP) ## The docstring examples of jaxpbr/.
	$(CPU) JAX_NUMPY_RANK_PROMOTION=raise $(PYTEST) -n $(PYTEST_WORKERS) --dist $(PYTEST_DIST) --doctest-modules jaxpbr $(PYTEST_ARGS)

notebooks: $(STAMP) ## Check and execute notebooks/ at small sizes.
	$(CPU) $(PYTEST) -n $(PYTEST_WORKERS) --dist $(PYTEST_DIST) -m notebooks tests/test_notebooks.py $(PYTEST_ARGS)

notebooks-sync: $(STAMP) ## Regenerate each notebooks/*.ipynb from its .py, outputs stripped.
	$(BIN)/python tests/test_notebooks.py

docs: $(STAMP) ## Build the docs strictly into $(SITE_DIR)/.
	$(BIN)/mkdocs build --strict --site-dir $(SITE_DIR)

bench: $(STAMP) ## Run each benchmarks/bench_*.py.
	@test -n "$(BENCHMARKS)" || { echo "no benchmarks/bench_*.py found" >&2; exit 1; }
	for script in $(BENCHMARKS); do $(BIN)/python "$$script"; done

clean: ## Remove outputs and caches (keeps .venv).
	rm -rf out site .pytest_cache .mypy_cache .ruff_cache .hypothesis .cache build dist
	find . -path ./$(VENV) -prune -o -type d \( -name __pycache__ -o -name .ipynb_checkpoints \) -print0 \
		| xargs -0 rm -rf

distclean: clean ## Also remove .venv and .venv-jax-min.
	rm -rf $(VENV) $(VENV_MIN)
