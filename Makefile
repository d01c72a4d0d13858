# covcli developer tasks. `make setup` once, then `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup test test-slow lint schemas bench bench-maps golden clean clean-numba

setup:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# compat: a plain path in a .pth file, where the default editable finder costs every process
	# about 30 ms; setuptools calls the mode transitional, so the default stands in if it goes
	$(BIN)/python -m pip install --quiet -e '.[dev]' --config-settings editable_mode=compat \
		|| $(BIN)/python -m pip install --quiet -e '.[dev]'
	# bytecode now, for shells that set PYTHONDONTWRITEBYTECODE (every command would compile covcli)
	$(BIN)/python -m compileall -q covcli
	# numba's machine code now (about 40 s), not in the first run (37 s for the quick start's)
	$(BIN)/covcli warmup

test:
	$(BIN)/python -m pytest -q -m "not slow"

test-slow:
	$(BIN)/python -m pytest -q -m slow

lint:
	$(BIN)/ruff check covcli tests benchmarks experiments
	$(BIN)/ruff format --check covcli tests benchmarks experiments

schemas:
	$(BIN)/covcli schemas schemas

# every stage's time and peak memory, scaling tables and plot, then the ratio benchmarks
bench:
	$(BIN)/python benchmarks/bench_pipeline.py
	$(BIN)/python benchmarks/bench_movemap.py
	$(BIN)/python benchmarks/bench_divide.py
	$(BIN)/python benchmarks/bench_plan.py

# the division on every map of ../shared/maps and on generated maps, 2 to 32 robots, random and
# docked starts, against the report's update; then whole `covcli divide` processes on large maps
bench-maps:
	$(BIN)/python benchmarks/bench_divide_maps.py --jobs 2
	$(BIN)/python benchmarks/bench_divide_cli.py

# rewrite the golden artefacts of tests/golden/ (after a deliberate change of results)
golden:
	$(BIN)/python -m tests.golden_scenarios

# numba's cache (cache=True) does not notice a change in a kernel that another file's kernel calls:
# after editing covcli/divide/kernels.py, balance.py or growth.py, run `make clean-numba`
clean-numba:
	find covcli -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-numba
	rm -rf $(VENV) build *.egg-info .pytest_cache
