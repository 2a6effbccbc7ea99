# flowtrack: `make run` flies the default scenario, `make test` runs the whole suite.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench install clean clean-jit

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,gym]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/flowtrack run

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

bench: $(STAMP)
	$(BIN)/flowtrack bench

clean: clean-jit
	rm -rf $(VENV) runs .pytest_cache

# numba's on-disk cache does not notice when a kernel a cached kernel calls changes in another
# module (the optimiser's rollout calls planner/avoidance/ifds.py): after editing a kernel, drop the cache.
clean-jit:
	find planner sim -name '*.nbi' -delete -o -name '*.nbc' -delete
