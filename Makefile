# linesight — the two commands: `make demo` and `make test`.
# Both create .venv when it is missing (torch==2.13.0 first, then the project).

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
LS     := $(VENV)/bin/linesight
DATA   ?= data
# Cores used by tests (pytest-xdist) and batch inspection.
JOBS   ?= $(shell $(PYTHON) -c "import os; print(min(os.cpu_count() or 1, 4))")

.PHONY: install demo test test-slow lint schemas bench clean

$(VENV)/.installed: pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[dev]"
	@touch $@

install: $(VENV)/.installed

demo: install
	$(PY) -m linesight.demo --data $(DATA) --jobs $(JOBS)

test: install
	@mkdir -p build
	$(PY) -m pytest -q -n $(JOBS) --timeout 300 --basetemp=build/pytest

test-slow: install
	@mkdir -p build
	$(PY) -m pytest -q -n $(JOBS) -m slow --timeout 1800 --basetemp=build/pytest-slow

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

schemas: install
	$(LS) schemas docs/schemas

clean:
	rm -rf $(DATA) .pytest_cache build *.egg-info
