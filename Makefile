# The README's commands. Everything installs into .venv on first use.
PYTHON ?= python3
VENV   ?= .venv
# torch as pip finds it: from PyPI's default index on Linux x86_64 that is the CUDA build
# (about 530 MB, plus CUDA packages); TORCH_INDEX=https://download.pytorch.org/whl/cpu gets
# the CPU-only one. TORCH=torch leaves the version free.
TORCH  ?= torch==2.13.0
TORCH_INDEX ?=
BIN    := $(VENV)/bin
TORCH_FROM := $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX),)
STAMP  := $(VENV)/.installed
ARGS   ?=
PYTEST_ARGS ?=

.PHONY: install install-runtime train test test-fast check-tuned lint mutants bench bench-parity clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $(TORCH_FROM) "$(TORCH)"
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

# what running ddpg needs and no more (plot's statistics included; no test or lint tools)
install-runtime:
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $(TORCH_FROM) "$(TORCH)"
	$(BIN)/python -m pip install --quiet -e ".[stats]"

train: install
	$(BIN)/ddpg train env=cartpole_swingup $(ARGS)

# tests/test_slurm.py starts a one-node SLURM where it can (root, apt-get) and skips where not
test: install
	$(BIN)/python -m pytest -n auto --dist loadgroup $(PYTEST_ARGS)

# no learning checks, no ddpg subprocesses, no long checks (`thorough`); on every core
test-fast: install
	$(BIN)/python -m pytest -n auto --dist loadgroup -m "not slow and not thorough" $(PYTEST_ARGS)

# about 4 minutes: fails if preset=tuned or preset=td3 stops learning cartpole_swingup
check-tuned: install
	$(BIN)/python -m pytest -m slow -k "tuned_preset or td3_preset" $(PYTEST_ARGS)

# does the fast tier catch each planted mistake (bench/mutants.py)? Two at a time; exit 1 if
# one survives; writes bench/results/mutants.json (about 15 minutes on 2 cores)
mutants: install
	$(BIN)/python bench/mutants.py --jobs 2 $(ARGS)

# ruff's lint (complexity included: C901), its formatting, and mypy over the package
lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy ddpg_cli

# Throughput against Stable-Baselines3: a separate environment, never the project's own deps.
BENCH_VENV ?= bench/.venv-bench
BENCH_STAMP := $(BENCH_VENV)/.installed
BENCH_ARGS ?=

$(BENCH_STAMP): pyproject.toml
	test -x $(BENCH_VENV)/bin/python || $(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(BENCH_VENV)/bin/python -m pip install --quiet $(TORCH_FROM) "$(TORCH)"
	$(BENCH_VENV)/bin/python -m pip install --quiet -e ".[stats]" "stable-baselines3==2.9.2" "shimmy[dm-control]==2.0.1"
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BENCH_VENV)/bin/python bench/throughput.py $(BENCH_ARGS)

# Learning curves against Stable-Baselines3 DDPG at its settings (about 20 minutes on 2 cores)
bench-parity: $(BENCH_STAMP)
	$(BENCH_VENV)/bin/python bench/parity.py $(BENCH_ARGS)

clean:
	rm -rf build dist *.egg-info .pytest_cache .ruff_cache
