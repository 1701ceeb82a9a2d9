# make demo : a whole teaching session in simulation (default scenario), summary table at the end
# make test : the test suite (tick tests against the simulation included)
# Both build .venv from nothing first (tools/setup.sh).
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= runs/demo

.PHONY: setup demo test bench clean
setup:
	@bash tools/setup.sh

demo: setup
	$(PY) -m gazeteach teach --backend sim --scenario default --out $(OUT) --overwrite

test: setup
	$(PY) -m pytest -q

clean:
	rm -rf runs .pytest_cache
