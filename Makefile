# chainsym: `make demo` and `make test` work on a fresh machine with Python 3.10+ and a C compiler.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.chainsym-installed
JOBS   ?= 2

.PHONY: setup demo test test-slow fuzz bench bench-big wheel-check clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# pip >= 22 installs the project editable from pyproject.toml; an older one is upgraded
	$(BIN)/python -c "import pip, sys; sys.exit(int(pip.__version__.split('.')[0]) < 22)" \
	  || $(BIN)/python -m pip install --quiet --upgrade pip
	# --no-compile: the packages' bytecode is written when a module is first imported, not
	# for all of SymPy, SciPy and pandas at install time (half of a fresh set-up's time)
	$(BIN)/python -m pip install --quiet --no-compile -e '.[test,cosim,pandas]'
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/chainsym check specs/paper-unicycle.yaml
	$(BIN)/chainsym generate specs/paper-unicycle.yaml
	for law in kinematic adaptive robust; do \
	  $(BIN)/chainsym simulate specs/paper-unicycle.yaml --law $$law || exit $$?; \
	done
	@echo "results and plots under results/paper-unicycle/"

test: setup
	$(BIN)/python -m pytest -q -n $(JOBS) --dist worksteal

test-slow: setup
	$(BIN)/python -m pytest -q -n $(JOBS) --dist worksteal -m slow

fuzz: setup
	CHAINSYM_FUZZ_EXAMPLES=10000 $(BIN)/python -m pytest -q -m slow tests -k fuzz

# BENCH_ARGS: e.g. BENCH_ARGS="--only dynamic,scale" or "--big"
bench: setup
	$(BIN)/python benchmarks/run.py $(BENCH_ARGS)

# part scale also at 1,000,000 agents (minutes)
bench-big: setup
	$(BIN)/python benchmarks/run.py --only scale --big $(BENCH_ARGS)

# build a wheel, install it into a fresh venv outside the checkout, generate and simulate
wheel-check:
	PYTHON=$(PYTHON) .ci/wheel-check

clean:
	rm -rf generated/*/ results/ .pytest_cache
