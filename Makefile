# Two commands for a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: run test setup lint format bench clean

$(BIN)/proxrl: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip -q
	$(BIN)/pip install -q torch==2.13.0  # the CPU wheel first, so that stable-baselines3 never pulls a CUDA build
	$(BIN)/pip install -q -e ".[dev,ray,envpool,mjx,sb3]"
	touch $(BIN)/proxrl

setup: $(BIN)/proxrl

RUN_DIR ?= runs/pc-ppo-hopper

## Train PC-PPO on Hopper-v5 with the defaults (1M steps) into $(RUN_DIR); run again to resume it.
run: setup
	@if [ -d $(RUN_DIR)/checkpoints ] && ls $(RUN_DIR)/checkpoints/ckpt_*.msgpack >/dev/null 2>&1; then \
		$(BIN)/proxrl resume $(RUN_DIR); \
	else \
		$(BIN)/proxrl train --env Hopper-v5 --algo pc-ppo --run-dir $(RUN_DIR); \
	fi

## Lint (ruff) and run the test suite.
test: setup
	$(BIN)/ruff check proxrl tests bench experiments examples
	$(BIN)/ruff format --check proxrl tests bench experiments examples
	$(BIN)/pytest -q

format: setup
	$(BIN)/ruff format proxrl tests bench experiments examples
	$(BIN)/ruff check --fix proxrl tests bench experiments examples

bench: setup
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
