# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
# Both create the virtual environment (.venv) and install mvitac into it with pip first.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
DEMO_OUT ?= demo-out

.PHONY: demo test lint bench venv clean

$(VENV)/.installed: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $@

venv: $(VENV)/.installed

demo: $(VENV)/.installed
	$(VENV)/bin/mvitac demo $(DEMO_OUT)

test: $(VENV)/.installed
	$(PY) -m pytest

# Style and import order (ruff, configured in pyproject.toml); .ci/run runs it before the tests.
lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .

# The benchmarks (9.2 min measured on 2 idle cores; the first run also writes the synthetic videos,
# ~2.5 min): prints the tables and rewrites docs/performance.md.
bench: $(VENV)/.installed
	$(PY) -m bench.run_all

clean:
	rm -rf $(DEMO_OUT) build dist *.egg-info
