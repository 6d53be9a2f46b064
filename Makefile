# Every target installs what it needs: on a fresh clone `make transitions` or `make test` works as
# the first command ever typed. CI calls the same targets (.ci/run).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

BAGS   ?= data/sample_explore.bag
OUT    ?= out/transitions
TABLE  ?= $(OUT)
TASK   ?= data/tasks/sample_goal_change.toml
REPLICATE_OUT ?= out/replicate

.PHONY: install test lint type bench transitions replicate clean help

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,dask]'
	$(BIN)/python -m pip install --quiet torch==2.13.0  # the DQN's CPU build (pyproject: dqn extra); unpinned pulls CUDA
	@touch $(STAMP)

install: $(STAMP)  ## create .venv and install metanav with its dev tools

test: $(STAMP)  ## run the unit tests
	$(BIN)/python -m pytest -q -m "not slow"

lint: $(STAMP)  ## ruff and mypy
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

type: $(STAMP)  ## mypy alone
	$(BIN)/mypy

bench: $(STAMP)  ## benchmarks (minutes; figures printed and written to bench/results/)
	$(BIN)/python -m bench

transitions: $(STAMP)  ## bags -> states/steps/transitions tables (BAGS="a.bag b.bag" OUT=dir)
	$(BIN)/metanav transitions $(BAGS) -o $(OUT)

replicate: $(STAMP)  ## the paper's protocol on the table of `make transitions` (TABLE=dir TASK=file)
	$(BIN)/metanav replicate $(TABLE) --task $(TASK) -o $(REPLICATE_OUT)

clean:  ## remove outputs and the virtual environment
	rm -rf out $(VENV) .mypy_cache .ruff_cache .pytest_cache
