# vdiff: `make help` lists the targets. Every target that needs the environment depends on
# `install`, so `make train` and `make test` work on a fresh clone with nothing before them.

SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
VDIFF := $(VENV)/bin/vdiff
STAMP := $(VENV)/.installed

# Training choices (see conf/): make train PARAM=v MAZE=umaze BUDGET=cpu ETA=0.5 SEED=0
MAZE ?= umaze
BUDGET ?= cpu
VARIANT ?= vd
PARAM ?=
ETA ?=
SEED ?= 0
ARGS ?=
TRAIN_ARGS := maze=$(MAZE) budget=$(BUDGET) variant=$(VARIANT) seed=$(SEED) \
	$(if $(PARAM),param=$(PARAM)) $(if $(ETA),diffusion.eta=$(ETA)) $(ARGS)

# Table I: make reproduce-table MAZES=umaze BUDGET=cpu SEEDS=3 FORCE=1 (docs/usage.md);
# FROM_RELEASED=1 trains nothing and re-evaluates the committed released models instead.
MAZES ?= umaze medium large
SEEDS ?= 3
FORCE ?=
FROM_RELEASED ?=
comma := ,
empty :=
space := $(empty) $(empty)
TABLE_ARGS := mazes=$(subst $(space),$(comma),$(strip $(MAZES))) budget=$(BUDGET) seeds=$(SEEDS) \
	$(if $(filter 1 true yes,$(FORCE)),force=true) \
	$(if $(filter 1 true yes,$(FROM_RELEASED)),from_released=true) $(ARGS)

.DEFAULT_GOAL := help
.PHONY: help install train data refscores test test-fast lint bench tensorboard clean sweep compare-planners notebook-strip \
	reproduce-table gpu-table

help: ## List the targets
	@awk 'BEGIN {FS = ":.*## "} /^[a-zA-Z_-]+:.*## / {printf "  \033[36m%-14s\033[0m %s\n", $$1, $$2}' $(MAKEFILE_LIST)
	@echo "  Variables: MAZE=$(MAZE) BUDGET=$(BUDGET) VARIANT=$(VARIANT) PARAM=$(PARAM) ETA=$(ETA) SEED=$(SEED) ARGS='key=value ...'"

# One installer at a time (flock): two `make train` started together must not both pip
# into the same venv; the second waits, then finds the stamp fresh and skips.
$(STAMP): pyproject.toml
	@flock .install.lock bash -c '[ $(STAMP) -nt pyproject.toml ] && exit 0; set -ex; \
	  test -x $(PY) || python3 -m venv $(VENV); \
	  $(PY) -m pip install -q --upgrade pip; \
	  $(PY) -m pip install -q -e ".[dev]"; \
	  touch $(STAMP)'

install: $(STAMP) ## Create .venv and install vdiff with its pinned dependencies

train: install ## Train a planner (default: U-Maze, v-prediction, cpu budget); makes the dataset if missing
	$(VDIFF) train $(TRAIN_ARGS)

data: install ## Generate the Maze2D dataset of MAZE (D4RL's procedure, 1M/2M/4M steps)
	$(VDIFF) data generate maze2d-$(MAZE)-v1

refscores: install ## Measure random / expert / oracle returns of MAZE (100 episodes)
	$(VDIFF) refscores $(MAZE)

reproduce-table: install ## Train and evaluate every column of Table I (recorded; MAZES SEEDS FORCE=1 FROM_RELEASED=1)
	$(VDIFF) reproduce-table $(TABLE_ARGS)

gpu-table: install ## Table I's U-Maze columns on one GPU in under 15 minutes (results/gpu/)
	scripts/gpu_table.sh

STUDY ?= horizon-$(MAZE)-$(BUDGET)
SAMPLER ?= grid
sweep: install ## The halved-horizon Optuna study on MAZE/BUDGET (SAMPLER=grid|cross|tpe; resumable; STUDY=name)
	$(PY) sweeps/horizon.py maze=$(MAZE) budget=$(BUDGET) sampler=$(SAMPLER) study=$(STUDY) $(ARGS)

# the committed results/planners/umaze/ are of VD seeds 0 and 1 (COMPARE_SEEDS="0 1 2" adds seed 2)
COMPARE_SEEDS ?= 0 1
compare-planners: install ## The planner grid (conf/compare/planners.yaml) on the released VD models of MAZE/BUDGET (COMPARE_SEEDS) -> results/planners/MAZE/
	$(VDIFF) compare $(foreach s,$(COMPARE_SEEDS),releases/$(BUDGET)/$(MAZE)/vd/seed$(s).safetensors) \
	  episodes=50 out=results/planners/$(MAZE)

notebook-strip: install ## Strip outputs from notebooks/*.ipynb before committing
	$(PY) notebooks/strip_outputs.py

TEST_WORKERS ?= auto
test: install ## Run the test suite on every core, one test file per worker (pytest-xdist; CI runs exactly this)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

test-fast: install ## The suite without the tests marked slow (end-to-end table, kill -9, DDP, PostgreSQL)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "not slow"

lint: install ## Ruff over the package, tests and scripts; the module contracts (pyproject.toml)
	$(VENV)/bin/ruff check vdiff tests benchmarks notebooks scripts $(wildcard sweeps/*.py)
	$(VENV)/bin/lint-imports

bench: install ## Speed benchmarks (data generation, model step, planning); not tests
	$(PY) benchmarks/run_all.py

tensorboard: install ## Serve the TensorBoard logs of runs/ on port 6006
	$(VENV)/bin/tensorboard --logdir runs --port 6006 --bind_all

clean: ## Remove caches (keeps .venv, data/ and runs/)
	rm -rf .pytest_cache .ruff_cache
	find . -name __pycache__ -prune -exec rm -rf {} +
