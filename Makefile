# Everything a fresh machine with Python 3.11+ needs. `make demo` and `make test` do all set-up.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-browser lint bench paper tune soak clean install

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,viz]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/ddsmc demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

# The web dashboard in a real (headless) browser: Debian's chromium + playwright.
test-browser: $(STAMP)
	command -v chromium >/dev/null || (apt-get update -qq && apt-get install -y -qq chromium)
	$(BIN)/python -m pip install --quiet -e '.[browser]'
	$(BIN)/python -m pytest -q -m browser tests/observability/test_browser.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m bench.run

paper: $(STAMP)
	$(BIN)/ddsmc experiment --paper --out out/paper

tune: $(STAMP)
	$(BIN)/python -m sitl.tuning configs/experiments/tuning.yaml

# 9 drones for 30 minutes (not in CI): missed deadlines, memory, logs. See docs/reliability.md.
soak: $(STAMP)
	$(BIN)/python -m bench.soak --drones 9 --minutes 30 --out out/soak

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
