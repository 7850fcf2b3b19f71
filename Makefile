# Two commands on a fresh machine: `make run` (the main job) and `make test` (the suite).
# Each creates .venv and installs what it needs.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install run test bench lint fix mutate clean firmware

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,lint]'
	$(MAKE) -C shim
	touch $@

install: $(BIN)/.installed

# sonarhil run writes out/arena-grid/ (its default: out/<scenario>-<method>/)
run: install
	$(BIN)/sonarhil run

test: install
	@if command -v sdcc >/dev/null; then $(MAKE) firmware; else echo "sdcc not installed: tests/test_firmware.py will fail (apt-get install sdcc sdcc-ucsim)"; fi
	$(BIN)/python -m pytest

# The robot's 8051 firmware and its buggy variants (docs/firmware.md); needs sdcc.
firmware:
	@command -v sdcc >/dev/null || { echo "sdcc not installed: apt-get install sdcc sdcc-ucsim"; exit 2; }
	$(MAKE) -C firmware

# Static checks (docs/DEVELOPING.md, "Tooling"). The shim is rebuilt (-B) so its warnings are
# seen on every run, and with -Werror.
lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache
	$(MAKE) -B -C shim CFLAGS='-O2 -g -Werror'

# The mechanical pass: ruff's autofixes, then the formatter.
fix: install
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

bench: install
	for b in bench/bench_*.py; do $(BIN)/python $$b || exit 1; done

# Mutation testing of protocol/ and conformance/ with mutmut ([tool.mutmut] in pyproject.toml);
# about 20 minutes on 2 cores. `$(BIN)/mutmut results` lists the survivors, `mutmut show NAME` one diff.
mutate: install
	$(BIN)/pip install -q 'mutmut>=3.2,<4'
	HYPOTHESIS_PROFILE=mutate $(BIN)/mutmut run --max-children $${MUTATE_JOBS:-2}
	$(BIN)/mutmut export-cicd-stats >/dev/null 2>&1 || true
	$(BIN)/mutmut results | grep -c ': survived' || true

clean:
	rm -rf $(VENV) out build *.egg-info mutants
