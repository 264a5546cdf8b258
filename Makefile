# The two commands of the README: `make demo` and `make test`. Each does its own set-up
# (scripts/setup.sh: system MPI + parallel HDF5, .venv/, mpi4py and h5py from source).
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: setup demo test bench clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(VENV)/bin/fbm-sim --L 65 --gamma 2.2 --seed 7

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) bench/bench_sim.py

clean:
	find . -name __pycache__ -prune -exec rm -rf {} +
