# Two commands for a fresh machine: `make run` and `make test`.
#   make run   installs the core only (pip install -e .: JAX, Flax, Gymnasium + MuJoCo, ...; about 1.1 GB)
#   make setup-torch  the core plus the PyTorch extras (.[sb3]: PyTorch's CPU wheel, Stable-Baselines3,
#              TensorBoard; about 2.0 GB in all)
#   make test  installs what the test suite and the docs build need (.[test]: the core plus pytest, ruff, Ray,
#              EnvPool, MJX, W&B, MkDocs, PyTorch's CPU wheel and Stable-Baselines3; about 3.5 GB)
# (sizes: bench/install_sizes.py, the files of each set as installed, measured 2026-12-22; du -sh .venv agrees)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
CORE_STAMP := $(VENV)/.installed-core
TEST_STAMP := $(VENV)/.installed-test
TORCH_STAMP := $(VENV)/.installed-torch

.PHONY: run test test-isa setup setup-test setup-torch lint format docs docs-serve bench clean

$(BIN)/python:
	@echo ">> creating the virtual environment $(VENV) ($(PYTHON) -m venv)"
	$(PYTHON) -m venv $(VENV)
	@$(BIN)/pip install --upgrade pip -q

$(CORE_STAMP): pyproject.toml | $(BIN)/python
	@echo ">> installing proxrl and its core dependencies (JAX, Flax, Optax, Gymnasium + MuJoCo, ...):"
	@echo ">> about 1.1 GB; 2-5 minutes on a 2-core machine with a fast connection, once"
	$(BIN)/pip install --progress-bar off -e .
	@touch $@

$(TEST_STAMP): pyproject.toml | $(BIN)/python
	@echo ">> installing proxrl with the test extras (.[test]: pytest, ruff, hypothesis, Ray, EnvPool, MJX, W&B, MkDocs,"
	@echo ">> PyTorch (CPU) and Stable-Baselines3): about 3.5 GB; 5-10 minutes on a 2-core machine with a fast connection, once"
	$(BIN)/pip install --progress-bar off torch==2.13.0  # the CPU wheel first, so that stable-baselines3 never pulls a CUDA build
	$(BIN)/pip install --progress-bar off -e ".[test]"
	@touch $@ $(CORE_STAMP)

setup: $(CORE_STAMP)

setup-test: $(TEST_STAMP)

## The PyTorch route (docs/pytorch.md): proxrl.sb3.PCPPO, proxrl.torch and examples/cleanrl_pc_ppo.py.
$(TORCH_STAMP): pyproject.toml | $(BIN)/python
	@echo ">> installing proxrl with the PyTorch extras (.[sb3]: PyTorch's CPU wheel, Stable-Baselines3, TensorBoard):"
	@echo ">> about 2.0 GB with the core; 3-6 minutes on a 2-core machine with a fast connection, once"
	$(BIN)/pip install --progress-bar off torch==2.13.0  # the CPU wheel first, so that stable-baselines3 never pulls a CUDA build
	$(BIN)/pip install --progress-bar off -e ".[sb3]"
	@touch $@ $(CORE_STAMP)

setup-torch: $(TORCH_STAMP)

RUN_DIR ?= runs/pc-ppo-hopper
# more `proxrl train` options for `make run`, e.g. make run ARGS="--total-steps 200000 --env-processes 2"
ARGS ?=

## Train PC-PPO on Hopper-v5 with the defaults (1M steps) into $(RUN_DIR); run again to resume it.
## Ctrl-C writes a checkpoint and ends without a make error: the shell of the recipe traps SIGINT (so it outlives
## the trainer, which handles it) and turns the trainer's status 130 ("interrupted, checkpoint written") into 0.
## On an existing run, ARGS go to `proxrl resume` as far as it takes them (--total-steps); the rest are ignored,
## and one line says so and how to start afresh.
run: setup
	@trap 'true' INT; if [ -d $(RUN_DIR)/checkpoints ] && ls $(RUN_DIR)/checkpoints/ckpt_*.msgpack >/dev/null 2>&1; then \
		set -- $(ARGS); keep=""; drop=""; \
		while [ $$# -gt 0 ]; do \
			case "$$1" in \
				--total-steps=*) keep="$$keep $$1"; shift;; \
				--total-steps) if [ $$# -ge 2 ]; then keep="$$keep $$1 $$2"; shift 2; else drop="$$drop $$1"; shift; fi;; \
				*) drop="$$drop $$1"; shift;; \
			esac; \
		done; \
		if [ -n "$$drop" ]; then echo "make run: ARGS$$drop ignored: $(RUN_DIR) holds a run, which resumes with its own settings (resume takes --total-steps); to start afresh: make run RUN_DIR=runs/another ARGS=\"...\" (or move $(RUN_DIR) aside)"; fi; \
		$(BIN)/proxrl resume $(RUN_DIR) $$keep; \
	else \
		$(BIN)/proxrl train --env Hopper-v5 --algo pc-ppo --run-dir $(RUN_DIR) $(ARGS); \
	fi; rc=$$?; if [ $$rc -eq 130 ]; then exit 0; fi; exit $$rc

## Lint (ruff), build the docs (strict) and run the test suite.
test: setup-test
	$(BIN)/ruff check proxrl tests bench experiments examples
	$(BIN)/ruff format --check proxrl tests bench experiments examples
	$(BIN)/mkdocs build --strict --quiet --site-dir $(VENV)/site
	$(BIN)/pytest -q -n logical --maxprocesses=4 --dist loadgroup --durations=15

## The same checks with XLA's CPU instruction set capped (ISA=AVX2 by default; AVX or SSE4_2 go lower): the suite
## must pass on any x86-64 CPU, not only on the one that recorded the golden runs (CONTRIBUTING.md, "Two CPUs").
ISA ?= AVX2
test-isa: setup-test
	XLA_FLAGS="$(strip $(XLA_FLAGS) --xla_cpu_max_isa=$(ISA))" $(MAKE) --no-print-directory test

## Build the documentation site into site/ (MkDocs, strict: a broken link or reference fails).
docs: setup-test
	$(BIN)/mkdocs build --strict --site-dir site

docs-serve: setup-test
	$(BIN)/mkdocs serve

format: setup-test
	$(BIN)/ruff format proxrl tests bench experiments examples
	$(BIN)/ruff check --fix proxrl tests bench experiments examples

bench: setup
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) runs site .pytest_cache .ruff_cache
