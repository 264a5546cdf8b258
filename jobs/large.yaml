# Beyond the paper: L up to 2049, where the crossover in gamma can be located more precisely
# than the paper could ("limited precision of calculations" at L <= 257). Every size here
# runs the fast method (method: auto takes it from L = 65 up; see bench/README.md). One core
# of a 2-core Intel Xeon takes about 37 s for a realization at L = 1025 and about 10 minutes
# at L = 2049 (gamma = 2.2), so the 2049 row alone is about 9 core-hours: a cluster's job
# (`fbm-campaign plan jobs/large.yaml` for the estimate; its cost model runs low at 2049).
# L = 4097 is not here: by the measured factor of about 17 per doubling from 1025 to 2049 a
# realization there would take about 3 hours (bench/README.md).
#
#   sbatch jobs/slurm.sbatch jobs/large.yaml
name: large
output: large.h5
seed: 2002
method: auto
model: {rho: 2.0, sigma0: 1.0, distribution: weibull}
grid:
  gamma: [0.0, 1.0, 1.8, 1.9, 2.0, 2.1, 2.2, 2.3, 2.4, 2.5, 2.6, 3.0, 5.0, 9.0]
  L: [129, 257, 513, 1025, 2049]
  realizations: {129: 20, 257: 20, 513: 20, 1025: 20, 2049: 4}
record: {maps: 2, stress: false}
