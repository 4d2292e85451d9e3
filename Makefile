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

# Two workers, whole files each (a file's module fixtures are built once; the files that
# share the demo on one worker, tests/conftest.py): the suite's wall time about halves on two
# cores (9 to 5 minutes on a slow day here).
test: $(STAMP) browser
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n 2 --dist loadgroup

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

bench: $(STAMP)
	$(PY) benchmarks/bench_fit.py

# `make reproduce` writes out/reproduce/; `make reproduce UPDATE=1` rewrites the committed
# docs/results/ files (table2.md, table2.png, error_over_time.png, summary.json).
reproduce: $(STAMP)
	$(PY) benchmarks/reproduce_table2.py $(if $(UPDATE),--out docs/results,--out out/reproduce)

# Mutation testing (mutmut; slow, not part of `make test`): mutate the numerical modules one
# change at a time and run the fast test subset of pyproject's [tool.mutmut] on each mutant.
# The fitter's tests (marker "fit", seconds each) run only for the fitter's mutants
# (MUTATION_FIT). Writes docs/results/mutation.md (MUTATION_OUT). Modules are named by their
# path under handmodel/: `make mutation MUTATION_MODULES="hand.kinematics hand.parameters"`;
# `MUTATION_SAMPLE=60 MUTATION_SEED=0` runs a seeded random sample of 60 mutants per module
# (a sampled estimate with its interval; the whole set takes hours on this machine).
MUTATION_MODULES ?= hand.kinematics hand.digit hand.parameters hand.template evaluation.accuracy \
	hand.landmarks motion.posture motion.ik motion.motionfile hand.markermodel trials.formats trials.fileformat trials.trc \
	trials.markercsv simulate.synth \
	simulate.myohand.model \
	simulate.myohand.subject simulate.myohand.placement simulate.myohand.truth \
	simulate.myohand.trials simulate.myohand.oracle estimate.markerfit estimate.result estimate.fit
# the fitter's modules: their mutants run the "fit" tests too
MUTATION_FIT     := estimate.markerfit estimate.result estimate.fit
MUTATION_JOBS    ?= 1
MUTATION_SAMPLE  ?= 0
MUTATION_SEED    ?= 0
MUTATION_OUT     ?= docs/results/mutation.md
MUTATION_PICK     = $(PY) benchmarks/mutation_report.py --sample $(MUTATION_SAMPLE) \
	--seed $(MUTATION_SEED) --names
mutation: $(STAMP)
	$(PY) -m pip install --quiet -e ".[test,mutation]"
	@set -f; others="$(filter-out $(MUTATION_FIT),$(MUTATION_MODULES))"; \
	if [ -n "$$others" ]; then names=$$($(MUTATION_PICK) $$others) || exit 1; \
	  PYTEST_ADDOPTS='-m "not fit"' $(VENV)/bin/mutmut run --max-children $(MUTATION_JOBS) \
	    $$names || exit 1; fi
	@set -f; fit="$(filter $(MUTATION_FIT),$(MUTATION_MODULES))"; if [ -n "$$fit" ]; then \
	  names=$$($(MUTATION_PICK) $$fit) || exit 1; \
	  $(VENV)/bin/mutmut run --max-children $(MUTATION_JOBS) $$names || exit 1; fi
	$(PY) benchmarks/mutation_report.py --sample $(MUTATION_SAMPLE) --seed $(MUTATION_SEED) \
	  --out $(MUTATION_OUT) $(MUTATION_MODULES)

clean:
	rm -rf $(VENV) build dist *.egg-info out mutants
