# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
# Both create the virtual environment (.venv) and install mvitac into it with pip first.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
DEMO_OUT ?= demo-out

.PHONY: demo test lint bench venv clean

# The demo needs mvitac's own dependencies only; the tests and ruff also need the [dev] extras.
$(VENV)/.installed: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-dev: $(VENV)/.installed
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $@

venv: $(VENV)/.installed-dev

demo: $(VENV)/.installed
	$(VENV)/bin/mvitac demo $(DEMO_OUT)

test: $(VENV)/.installed-dev
	$(PY) -m pytest

# Style and import order (ruff, configured in pyproject.toml); .ci/run runs it before the tests.
lint: $(VENV)/.installed-dev
	$(VENV)/bin/ruff check .

# The benchmarks: prints the tables and rewrites bench/RESULTS.md, the run report (its duration
# is in it; the first run also writes the synthetic videos); docs/performance.md summarises it.
bench: $(VENV)/.installed-dev
	$(PY) -m bench.run_all

clean:
	rm -rf $(DEMO_OUT) build dist *.egg-info
