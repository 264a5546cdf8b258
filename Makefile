# The two commands of the README: `make demo` and `make test`. Each does its own set-up
# (scripts/setup.sh: system MPI + parallel HDF5, .venv/, mpi4py and h5py from source).
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: setup demo test bench clean

setup:
	@bash scripts/setup.sh

# The main job on a small default campaign: rank 0 manages, two workers, one HDF5 file.
demo: setup
	mpiexec.mpich -n 3 $(VENV)/bin/fbm-campaign run jobs/quick.yaml
	$(VENV)/bin/fbm-campaign status jobs/quick.yaml

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) bench/bench_sim.py
	$(PY) bench/bench_campaign.py

clean:
	find . -name __pycache__ -prune -exec rm -rf {} +
