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

# The numba kernels compile first ("flexteleop warmup": two processes, minutes on a fresh clone,
# a second once cached), while the test tools install and the checkers run, so that no test pays
# for it. Then the browser tests alone (beside other tests the page misses its interactivity
# budget); then the other serial tests (real processes on the bus, the 1 kHz loops:
# tests/conftest.py) run one at a time while the rest run beside them at the lowest CPU priority
# (nice 19: the serial ones get a core whenever they ask; their 1 kHz loops run SCHED_FIFO as
# root) -- the serial phase leaves about a core idle, so this saves ~100 s of 440 (measured,
# session 15). The offline tests' report follows the serial one's. pytest exits 5 when it
# collected no test: that is a failure here, said plainly.
test: $(STAMP)
	@( $(BIN)/flexteleop warmup > $(VENV)/warmup.log 2>&1; echo $$? > $(VENV)/warmup.rc ) & \
	$(MAKE) --no-print-directory $(TEST_STAMP) $(CHROMIUM) && \
	$(BIN)/ruff check console controller rigsim tests && $(BIN)/mypy; rc=$$?; \
	wait; cat $(VENV)/warmup.log; [ $$rc -eq 0 ] && [ "$$(cat $(VENV)/warmup.rc)" = 0 ]
	@$(BIN)/python -m pytest -m browser; rc0=$$?; \
	nice -n 19 $(BIN)/python -m pytest -m "not serial" > $(VENV)/offline-tests.log 2>&1 & offline=$$!; \
	$(BIN)/python -m pytest -m "serial and not browser"; rc2=$$?; \
	wait $$offline; rc1=$$?; echo "== the tests beside the serial ones (nice 19) =="; cat $(VENV)/offline-tests.log; \
	for rc in $$rc0 $$rc1 $$rc2; do if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; done; \
	[ $$rc0 -eq 0 ] && [ $$rc1 -eq 0 ] && [ $$rc2 -eq 0 ]

lint: $(TEST_STAMP)
	$(BIN)/ruff check console controller rigsim tests
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/flexteleop bench

clean:
	rm -rf $(VENV) build *.egg-info .mypy_cache
