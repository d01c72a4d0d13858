# Reproduce the report's experiments (chapters 3 and 4) on the JetBot arena.
#   make -C experiments all       every sweep (resumable, cached), then the tables and figures
#   make -C experiments readme    the same, and the tables copied into experiments/README.md
#   make -C experiments clean     forget the results (the stage cache stays)
# Each sweep is one `covcli batch`; rerunning recomputes only unfinished jobs.
COVCLI ?= ../.venv/bin/covcli
PYTHON ?= ../.venv/bin/python
JOBS ?= 2
OUT ?= results
SWEEPS := initial_positions cell_size robots heuristics weights team

.PHONY: all readme clean $(SWEEPS)
.DELETE_ON_ERROR:

all: $(OUT)/tables.md

# Some jobs are expected to fail at the trajectory stage (robots whose paths would collide): they
# are kept in the results with their error and their division and paths.
$(SWEEPS):
	$(COVCLI) batch sweeps/$@.yaml -o $(OUT)/$@ --jobs $(JOBS) --allow-failures

$(OUT)/tables.md: $(SWEEPS) tables.py
	$(PYTHON) tables.py $(OUT) -o $@

readme: all
	$(PYTHON) tables.py $(OUT) -o $(OUT)/tables.md --readme README.md

clean:
	rm -rf $(OUT)
