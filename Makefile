# Two entry points for a fresh machine: `make demo` and `make test`.
# Both create .venv (Python 3.11) if missing and install everything first.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow bench setup clean models

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/check_system_libs.sh
	bash scripts/check_system_libs.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/vhgrasp demo

test: $(STAMP)
	$(BIN)/pytest

test-slow: $(STAMP)
	$(BIN)/pytest -m slow

bench: $(STAMP) data/observations_val24
	@for b in benchmarks/bench_*.py; do echo "# $$b"; $(BIN)/python $$b || exit 1; done

# The stored observations of benchmarks/bench_decision.py and scripts/compare_decisions.py.
data/observations_val24: | $(STAMP)
	$(BIN)/vhgrasp generate --split validation --scenes 24 --scenes-per-variant 1 --seed 17 \
		--max-samples-per-scene 1 --out data/observations_val24

clean:
	rm -rf $(VENV) out cache *.egg-info

models: $(STAMP)
	$(BIN)/python -m vhgrasp.robot.armar6
