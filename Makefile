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

test: $(STAMP)
	$(BIN)/python -m pytest -q -rs

bench: $(STAMP)
	$(BIN)/python bench/offline.py
	$(BIN)/python bench/loop.py

clean:
	rm -rf $(VENV) runs
