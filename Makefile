# Two commands for a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: run test setup lint format bench clean

$(BIN)/proxrl: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip -q
	$(BIN)/pip install -q -e ".[dev,ray]"
	touch $(BIN)/proxrl

setup: $(BIN)/proxrl

## Train PC-PPO on Hopper-v5 with the defaults (1M steps), writing runs/pc-ppo-hopper.
run: setup
	$(BIN)/proxrl train --env Hopper-v5 --algo pc-ppo --run-dir runs/pc-ppo-hopper

## Lint (ruff) and run the test suite.
test: setup
	$(BIN)/ruff check proxrl tests bench experiments
	$(BIN)/ruff format --check proxrl tests bench experiments
	$(BIN)/pytest -q

format: setup
	$(BIN)/ruff format proxrl tests bench experiments
	$(BIN)/ruff check --fix proxrl tests bench experiments

bench: setup
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
