# Beyond the paper: L up to 1025, where the crossover in gamma can be located more precisely
# than the paper could ("limited precision of calculations" at L <= 257). Every size here
# runs the fast method (method: auto takes it from L = 65 up; see bench/README.md), which
# keeps an L = 1025 realization to under a minute on one core: about 4 core-hours in all
# (`fbm-campaign plan jobs/large.yaml`), most of it at L = 1025.
#
#   sbatch jobs/slurm.sbatch jobs/large.yaml
name: large
output: large.h5
seed: 2002
method: auto
model: {rho: 2.0, sigma0: 1.0, distribution: weibull}
grid:
  gamma: [0.0, 1.0, 1.8, 1.9, 2.0, 2.1, 2.2, 2.3, 2.4, 2.5, 2.6, 3.0, 5.0, 9.0]
  L: [129, 257, 513, 1025]
  realizations: 20
record: {maps: 2, stress: false}
