# Entry points.  Every target sets up first (idempotent, see tools/setup.sh).
VENV   := .venv
EXO    := $(VENV)/bin/exo
PYTEST := $(VENV)/bin/pytest

.PHONY: setup fmus demo test test-fast bench lint clean firmware flash

setup:
	@bash tools/setup.sh

fmus: setup
	$(EXO) build fmus
	$(EXO) build native

demo: fmus
	$(EXO) demo --out build/demo

test: fmus
	$(PYTEST) -q

# Local runs: skip the tests marked slow (whole-scenario runs, LQR/stability grids, dense
# scans, whole Modelica examples; CI runs them all with `make test`).
test-fast: fmus
	$(PYTEST) -q -m "not slow"

# Benchmarks print ratios measured side by side in one run; nothing is asserted.
bench: fmus
	$(VENV)/bin/python bench/bench_fmu.py
	$(VENV)/bin/python bench/bench_master.py
	$(VENV)/bin/python bench/bench_stability.py

lint: setup
	$(VENV)/bin/ruff check codegen orchestrator tests bench modelica

clean:
	rm -rf build

# Arduino DUE firmware: `make firmware`, `make flash PORT=...` (firmware/due/firmware.mk).
include firmware/due/firmware.mk
