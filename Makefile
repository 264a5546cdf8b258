# The two commands of the README: `make demo` and `make test`. Each does its own set-up
# (scripts/setup.sh: system MPI + parallel HDF5, .venv/, mpi4py and h5py from source).
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: setup demo repro crossover test bench mutants clean

setup:
	@bash scripts/setup.sh

# The main job on a small default campaign: rank 0 manages, two workers, one HDF5 file.
demo: setup
	mpiexec.mpich -n 3 $(VENV)/bin/fbm-campaign run jobs/quick.yaml
	$(VENV)/bin/fbm-campaign status jobs/quick.yaml
	$(VENV)/bin/fbm-analysis figures jobs/quick.h5 --out jobs/quick-figures
	@echo "figures of the quick campaign: jobs/quick-figures/ (PNG, with a CSV of each)"

# The reproduction of docs/REPRODUCTION.md: about an hour on two cores; resumable (run again).
repro: setup
	mpiexec.mpich -n 3 $(VENV)/bin/fbm-campaign run jobs/repro.yaml
	$(VENV)/bin/fbm-analysis figures jobs/repro.h5 --out jobs/repro-figures
	$(VENV)/bin/fbm-analysis crossover jobs/repro.h5 | tee jobs/repro-figures/crossover.txt
	$(VENV)/bin/fbm-analysis reproduce jobs/repro.h5 | tee jobs/repro-figures/reproduction.md
	@echo "figures of the reproduction: jobs/repro-figures/"

# Beyond the paper (docs/CROSSOVER.md): four campaigns, about 2 h on two cores; resumable.
CROSSOVER := crossover disorder-weibull1 disorder-weibull5 disorder-uniform
crossover: setup
	for c in $(CROSSOVER); do \
	    mpiexec.mpich -n 3 $(VENV)/bin/fbm-campaign run jobs/$$c.yaml || exit 1; \
	    $(VENV)/bin/fbm-campaign verify jobs/$$c.h5 || exit 1; \
	done
	mkdir -p jobs/crossover-figures
	$(VENV)/bin/fbm-analysis crossover $(CROSSOVER:%=jobs/%.h5) --peak-window 0.2 \
	    --out jobs/crossover-figures | tee jobs/crossover-figures/crossover.txt
	@echo "the crossover study: jobs/crossover-figures/"

# The tests in pytest-xdist workers, one per core up to four: the suite waits on MPI
# launches, signals and time limits more than it computes. Then those marked "alone" (the
# Slurm tests, whose 1-minute jobs are timed) in one process, with nothing else running. Both
# run whatever the first gives; TEST_WORKERS=0 runs the first in pytest's own process too.
TEST_WORKERS ?= $(shell python3 -c 'import os; print(min(4, len(os.sched_getaffinity(0))))')
test: setup
	status=0; \
	$(PY) -m pytest -n $(TEST_WORKERS) -m "not alone" || status=1; \
	$(PY) -m pytest -m alone || status=1; \
	exit $$status

# Seeded bugs the tests must catch (scripts/mutants.py): a table, exit 1 if one survives.
mutants: setup
	$(PY) scripts/mutants.py

bench: setup
	$(PY) bench/bench_sim.py
	$(PY) bench/bench_fast.py
	$(PY) bench/bench_campaign.py
	$(PY) bench/bench_throughput.py
	$(PY) bench/bench_cost.py

clean:
	find . -name __pycache__ -prune -exec rm -rf {} +
