# make demo : a whole teaching session in simulation (default scenario), watchable live on the
#             dashboard (its URL is printed first); ends in a summary table and runs/demo/summary.png
# make test : the layering contract, ruff, then the test suite (tick tests against the simulation, the
#             browser test included); `make lint` alone is the first part
# Both build .venv from nothing first (tools/setup.sh; the demo installs less than the tests).
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= runs/demo
DEMO_ARGS ?=

.PHONY: setup setup-test demo test lint clean
setup:
	@bash tools/setup.sh

setup-test:
	@bash tools/setup.sh --test

demo: setup
	$(PY) -m app teach --backend sim --scenario default --out $(OUT) --overwrite --dashboard $(DEMO_ARGS)

test: setup-test lint
	$(PY) -m pytest -q -n 2 --dist loadgroup --durations=25

# the layering contract, the linter and the formatter (configured in pyproject.toml)
lint: setup-test
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf runs .pytest_cache setup.log
