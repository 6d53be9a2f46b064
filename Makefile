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
GAP_OUT ?= out/gap

.PHONY: install test lint type bench transitions replicate gap gap-null clean help

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,dask,search]'
	$(BIN)/python -m pip install --quiet torch==2.13.0  # the DQN's CPU build (pyproject: dqn extra); unpinned pulls CUDA
	@echo "compiling the run engine into numba's cache (about 20 s, once per version of its sources)"
	$(BIN)/python -m metanav.sim.warm
	@touch $(STAMP)

install: $(STAMP)  ## create .venv and install metanav with its dev tools

test: $(STAMP)  ## run the unit tests
	$(BIN)/python -m pytest -q -m "not slow"

lint: $(STAMP)  ## ruff, mypy and the import contracts (the house plan)
	$(BIN)/ruff check --no-cache .  # no cache: the same verdict as on a fresh clone
	$(BIN)/ruff format --no-cache --check .
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache

type: $(STAMP)  ## mypy alone
	$(BIN)/mypy

bench: $(STAMP)  ## benchmarks (minutes; figures printed and written to bench/results/)
	$(BIN)/python -m bench

transitions: $(STAMP)  ## bags -> states/steps/transitions tables (BAGS="a.bag b.bag" OUT=dir)
	$(BIN)/metanav transitions $(BAGS) -o $(OUT)

replicate: $(STAMP)  ## the paper's protocol on the table of `make transitions` (TABLE=dir TASK=file)
	$(BIN)/metanav replicate $(TABLE) --task $(TASK) -o $(REPLICATE_OUT)

# The whole loop on the robot stand-in. The 1-hour sample in data/ never reaches the goal region, so
# this records the paper's 13 hours first (lz4, about 120 MB, a minute); about 8 minutes in all,
# most of it the TRIALS closed-loop trials (about 7 s each; lz4 bags, about 1.4 GB in all).
# AGENT=MB (or MF, ...) runs the same loop for another agent (docs/learned-simulator.md).
# The map is the robot's own (explore.truth/centres.parquet): the robot decided on those states.
# The simulator's model is chosen by held-out likelihood (--model auto); trials and replications
# count the inference cost in backups (--cost ops), so both sides run the same agent on any machine.
TRIALS ?= 40
AGENT  ?= MC-EC
gap: $(STAMP)  ## stand-in exploration -> transitions + model -> replications -> stand-in trials -> reality-gap report
	$(BIN)/metanav synth explore --hours 13 --seed 0 --compression lz4 --force -o $(GAP_OUT)/explore.bag
	$(BIN)/metanav transitions $(GAP_OUT)/explore.bag --map $(GAP_OUT)/explore.truth/centres.parquet --model auto -o $(GAP_OUT)/transitions
	$(BIN)/metanav synth trials --map $(GAP_OUT)/transitions/states.parquet --agent $(AGENT) --trials $(TRIALS) --steps 1600 --seed 1 --cost ops --compression lz4 -o $(GAP_OUT)/trial_bags
	$(BIN)/metanav replicate $(GAP_OUT)/transitions --task $(GAP_OUT)/trial_bags/task.toml --agents $(AGENT) --runs 100 --seed 2 --cost ops -o $(GAP_OUT)/replicate
	$(BIN)/metanav trials $(GAP_OUT)/trial_bags/trial_*.bag --map $(GAP_OUT)/transitions/states.parquet --agent $(AGENT) --seed 1 -o $(GAP_OUT)/trials
	$(BIN)/metanav gap --trials $(GAP_OUT)/trials --sim $(GAP_OUT)/replicate --table $(GAP_OUT)/transitions -o $(GAP_OUT)/report
	@echo "report: $(GAP_OUT)/report/report.md"

# The null of the trial path, after `make gap`: the same trials with the robot moved by the
# exploration's own table instead of physics, set against replications on that table (--model
# first: the world the null robot lives in); the report should find no gap, and its model
# scores should keep first order (docs/reality-gap).
gap-null: $(STAMP)  ## table-driven stand-in trials -> the same reading and report (after `make gap`)
	$(BIN)/metanav synth trials --map $(GAP_OUT)/transitions/states.parquet --agent $(AGENT) --trials $(TRIALS) --steps 1600 --seed 1 --cost ops --compression lz4 --dynamics table --table $(GAP_OUT)/transitions -o $(GAP_OUT)/table_bags
	$(BIN)/metanav replicate $(GAP_OUT)/transitions --task $(GAP_OUT)/table_bags/task.toml --agents $(AGENT) --runs 100 --seed 2 --cost ops --model first -o $(GAP_OUT)/table_replicate
	$(BIN)/metanav trials $(GAP_OUT)/table_bags/trial_*.bag --map $(GAP_OUT)/transitions/states.parquet --agent $(AGENT) --seed 1 -o $(GAP_OUT)/table_trials
	$(BIN)/metanav gap --trials $(GAP_OUT)/table_trials --sim $(GAP_OUT)/table_replicate --table $(GAP_OUT)/transitions -o $(GAP_OUT)/table_report
	@echo "report: $(GAP_OUT)/table_report/report.md"

clean:  ## remove outputs and the virtual environment
	rm -rf out $(VENV) .mypy_cache .ruff_cache .pytest_cache
