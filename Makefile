# The two commands of the README: `make demo` and `make test`.  Both create .venv and install.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test lint soak bench clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "mechalab needs Python >= 3.11 (rerun-sdk does)"'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/lab demo

# the offline tests (CPU only: cores, plants, controllers, figures) run on both cores; the live
# ones (processes over Zenoh, timing asserted) run alone, one at a time
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -m "not live and not soak" -n 2 --dist worksteal
	$(BIN)/python -m pytest -m "live and not soak"

lint: $(STAMP)
	$(BIN)/ruff check .

soak: $(STAMP)
	$(BIN)/python -m pytest -m soak

bench: $(STAMP)
	for b in bench/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
