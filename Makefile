# The two commands of the README: `make demo` and `make test`.  Both create .venv and install.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test lint soak bench clean compose-check constraints

# bytecode: compileall on both cores, without the packages' own test suites (2155 of 8178 modules);
# pip compiles every module on one core (on a 2-core VM: the same 54 s idle; beside a running fleet,
# pip's step 41 + 19 s against 110 s). The project's own is compiled before each run: where
# PYTHONDONTWRITEBYTECODE is set (as on that VM) every service of every fleet would otherwise
# compile its modules again at its start.
$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "mechalab needs Python >= 3.11 (rerun-sdk does)"'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e '.[dev]'
	$(BIN)/python -m compileall -q -j 0 -x '/tests?/' $(VENV)/lib
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m compileall -q -j 0 mechalab
	$(BIN)/lab demo

# the live tests (processes over Zenoh, timing asserted) run one at a time at normal priority;
# the offline ones (CPU only: cores, plants, controllers, figures) run beside them on both cores at
# SCHED_IDLE, in the CPU the fleets leave (tests/suite.py)
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m compileall -q -j 0 mechalab tests
	$(BIN)/python -m tests.suite

lint: $(STAMP)
	$(BIN)/ruff check .

soak: $(STAMP)
	$(BIN)/python -m pytest -m soak

bench: $(STAMP)
	for b in bench/*.py; do $(BIN)/python $$b || exit 1; done

# `docker compose up` on a real engine: a private dockerd, the image built, the fleet checked from
# the host, everything torn down (needs root; minutes; not in CI) -- tools/compose_check.py
compose-check: $(STAMP)
	$(BIN)/python tools/compose_check.py

# the image installs what CI tested: the versions of .venv
constraints: $(STAMP)
	$(BIN)/python -m pip freeze --exclude-editable | grep -v '^mechalab' > docker/constraints.txt

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
