# The reproduction campaign of docs/REPRODUCTION.md: the paper's sizes L = 33 ... 257, gamma
# from 0 to 9 with points every 0.1 between 1.6 and 2.8, 50 realizations each.
# About an hour on a 2-core machine (`fbm-campaign plan jobs/repro.yaml`):
#
#   make repro      # runs it under mpiexec -n 3, then makes the figures in repro-figures/
name: repro
# The direct method, as in the run docs/REPRODUCTION.md reports: `make repro` gives its table
# digit for digit. (With method: auto the cost model gives about a seventh of the time, and the
# results agree up to the rounding of the fast method.)
method: direct
output: repro.h5
seed: 2002
model: {rho: 2.0, sigma0: 1.0, distribution: weibull}
grid:
  gamma: [0.0, 0.5, 1.0, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 2.1, 2.2, 2.3, 2.4, 2.5, 2.6, 2.7,
          2.8, 3.0, 3.5, 4.0, 5.0, 7.0, 9.0]
  L: [33, 65, 129, 257]
  realizations: 50
record: {maps: 2}
