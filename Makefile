# Two commands: `make run` (the paper's experiment) and `make test` (the test suite).
# Each creates .venv when it is missing and installs the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run offline test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

RUN_DIR := runs/$(shell date +%Y%m%d-%H%M%S)

run: $(STAMP)
	$(BIN)/etilc launch --config config/paper.yaml --json $(RUN_DIR)/summary.json \
		--record $(RUN_DIR)/bag --checkpoint-dir $(RUN_DIR)/checkpoints
	$(BIN)/etilc report $(RUN_DIR)/bag --out $(RUN_DIR)/report
	@echo "run: $(RUN_DIR) (summary.json, bag/, checkpoints/, report/summary.md)"

offline: $(STAMP)
	$(BIN)/etilc offline --config config/paper.yaml --json $(RUN_DIR)/offline.json

# The offline tests in TEST_WORKERS processes (pytest-xdist), then the end-to-end ROS tests one at
# a time (two stacks at once would take each other's CPU); fails when either part fails.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(BIN)/python -m pytest -q -rs -n $(TEST_WORKERS) --ignore=tests/ros; offline=$$?; \
	$(BIN)/python -m pytest -q -rs tests/ros; ros=$$?; \
	test $$offline -eq 0 && test $$ros -eq 0

bench: $(STAMP)
	$(BIN)/python bench/offline.py
	$(BIN)/python bench/loop.py

clean:
	rm -rf $(VENV) runs
