# Two commands set everything up on a fresh machine: `make run` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test

.PHONY: run test lint bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(TEST_STAMP): $(STAMP) pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

# the browser end-to-end test drives Debian's chromium (Playwright never downloads a browser here)
CHROMIUM := /usr/bin/chromium
$(CHROMIUM):
	@if [ "$$(id -u)" -ne 0 ]; then echo "make test: needs Debian's chromium; run 'sudo apt-get install -y chromium'" >&2; exit 1; fi
	DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium || \
	  (apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium)

run: $(STAMP)
	$(BIN)/flexteleop up

# warmup compiles the numba kernels first, two processes at once (minutes on a fresh clone, a
# second once cached), so that no test pays for it; pytest exits 5 when it collected no test:
# that is a failure here, said plainly
test: $(TEST_STAMP) $(CHROMIUM)
	$(BIN)/ruff check console controller rigsim tests
	$(BIN)/mypy
	$(BIN)/flexteleop warmup
	@$(BIN)/python -m pytest; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; exit $$rc

lint: $(TEST_STAMP)
	$(BIN)/ruff check console controller rigsim tests
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/flexteleop bench

clean:
	rm -rf $(VENV) build *.egg-info .mypy_cache
