# flowtrack: `make run` flies the default scenario, `make test` runs the whole suite.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench install docs docs-build clean clean-jit

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,gym,docs,lint]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/flowtrack run

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

# ruff's linter with the rules of pyproject.toml ([tool.ruff]): pyflakes, pycodestyle, import order;
# then its formatter as a check (`ruff format .` fixes what it reports).
lint: $(STAMP)
	$(BIN)/ruff check --no-cache .
	$(BIN)/ruff format --check --no-cache .

bench: $(STAMP)
	$(BIN)/flowtrack bench

# The docs site from docs/ and the docstrings (mkdocs.yml): served with live reload, or built
# into site/ with every warning an error (as .ci/run does). griffe reads the API pages' source
# statically and looks for a folder named flowtrack: pyproject.toml maps the package to the
# repository root instead, so build/griffe/flowtrack/ links to the packages the pages document.
GRIFFE_PATH := build/griffe/flowtrack

$(GRIFFE_PATH):
	mkdir -p $@ && ln -sfn ../../../planner ../../../sim ../../../gym $@/

docs: $(STAMP) $(GRIFFE_PATH)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs serve

docs-build: $(STAMP) $(GRIFFE_PATH)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

clean: clean-jit
	rm -rf $(VENV) runs .pytest_cache site

# numba's cache lives in $FLOWTRACK_NUMBA_CACHE (default ~/.cache/flowtrack/numba), one folder per
# hash of the kernel sources (flowtrack/planner/jit_cache.py), so an edited kernel never loads stale
# machine code; clean-jit removes every such folder (and the in-tree caches of older checkouts).
clean-jit:
	rm -rf "$${FLOWTRACK_NUMBA_CACHE:-$${XDG_CACHE_HOME:-$$HOME/.cache}/flowtrack/numba}"
	find planner sim -name '*.nbi' -delete -o -name '*.nbc' -delete
