# Two commands on a fresh machine: `make demo`, then `make test`.
# Both create .venv and install the package with its test extra when needed.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: demo test lint bench reproduce install browser clean mutation

install: $(STAMP)

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

# Debian's chromium for the browser tests (never a downloaded browser build).
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "installing Debian's chromium for the viewer tests"; \
	  $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq chromium >/dev/null; }

demo: $(STAMP)
	$(VENV)/bin/handmodel demo --force

test: $(STAMP) browser
	$(PY) -m ruff check .
	$(PY) -m pytest -q

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

bench: $(STAMP)
	$(PY) scripts/bench_fit.py

reproduce: $(STAMP)
	$(PY) scripts/reproduce_table2.py

# Mutation testing (mutmut; slow, not part of `make test`): mutate the numerical modules one
# change at a time and run the fast test subset of pyproject's [tool.mutmut] on each mutant.
# The fitter's tests (marker "fit", seconds each) run only for fit.py's mutants. Writes
# docs/results/mutation.md. `make mutation MUTATION_MODULES="kinematics parameters"` for some.
MUTATION_MODULES ?= kinematics parameters template evaluation landmarks posture formats synth fit
MUTATION_JOBS    ?= 1
mutation: $(STAMP)
	$(PY) -m pip install --quiet -e ".[test,mutation]"
	@set -f; others="$(foreach m,$(filter-out fit,$(MUTATION_MODULES)),handmodel.$(m).*)"; \
	if [ -n "$$others" ]; then \
	  PYTEST_ADDOPTS='-m "not fit"' $(VENV)/bin/mutmut run --max-children $(MUTATION_JOBS) $$others \
	    || exit 1; fi
	@if [ -n "$(filter fit,$(MUTATION_MODULES))" ]; then \
	  $(VENV)/bin/mutmut run --max-children $(MUTATION_JOBS) "handmodel.fit.*" || exit 1; fi
	$(PY) scripts/mutation_report.py --out docs/results/mutation.md $(MUTATION_MODULES)

clean:
	rm -rf $(VENV) build dist *.egg-info out mutants
