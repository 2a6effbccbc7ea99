# flowtrack: `make run` flies the default scenario, `make test` runs the whole suite.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint typecheck bench install docs docs-build clean clean-jit

# The editable install.  pip's -e maps flowtrack to this checkout through setuptools' import hook,
# which mypy, pyright and IDEs cannot follow; so a .pth file also puts on sys.path a folder holding a
# folder flowtrack/ of symlinks to the package's parts in the checkout: a plain path that Python and
# the static tools both follow, and a new module or scenario file is there at once, without a
# reinstall (docs/engineering.md).  The parts are the top level of pyproject's packages (a link to
# the whole root would put .venv, and this very link, inside the package).
SRC_LINK := _flowtrack_src
PACKAGE_PARTS := __init__.py py.typed planner sim gym aircraft scenarios

#
# The kernels compile while pip installs: the packages a flight imports (KERNEL_DEPS, with their
# versions from pyproject.toml) go in first, then `flowtrack warmup` (numba filling its cache: about
# a minute of one core, shared out over one process per core) runs beside the install of everything
# else, and the install waits for it.
# A warm-up that fails only costs the first run that compile; its output is in $(WARMUP_LOG).
KERNEL_DEPS := numpy scipy filterpy numba jsbsim
WARMUP_LOG := $(VENV)/warmup.log
# Python (stdlib): the requirement strings of pyproject.toml's dependencies named in argv.
export PYPROJECT_DEPS := import re, sys, tomllib; deps = tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]; print(" ".join(d for d in deps if re.match(r"[A-Za-z0-9_.-]+", d)[0].lower() in sys.argv[1:]))

$(STAMP): pyproject.toml Makefile  # the recipe below is part of the install
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $$($(BIN)/python -c "$$PYPROJECT_DEPS" $(KERNEL_DEPS))
	site=$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))') && \
	  rm -rf "$$site/$(SRC_LINK)" && mkdir -p "$$site/$(SRC_LINK)/flowtrack" && \
	  for part in $(PACKAGE_PARTS); do ln -s "$(CURDIR)/$$part" "$$site/$(SRC_LINK)/flowtrack/"; done && \
	  echo "$$site/$(SRC_LINK)" > "$$site/$(SRC_LINK).pth"
	$(BIN)/python -m flowtrack.sim.tools.warmup > $(WARMUP_LOG) 2>&1 & warm=$$!; \
	  $(BIN)/python -m pip install --quiet -e '.[test,gym,docs,lint]'; status=$$?; \
	  if wait $$warm; then tail -n 1 $(WARMUP_LOG); \
	  else echo "flowtrack warmup failed (the first run compiles instead): $(WARMUP_LOG)"; fi; \
	  exit $$status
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

# mypy with the settings of pyproject.toml ([tool.mypy]) over flowtrack.planner, .sim and .gym;
# one sub-tree: `.venv/bin/mypy -p flowtrack.sim` (or a module: -m flowtrack.sim.run.loop).
typecheck: $(STAMP)
	$(BIN)/mypy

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
