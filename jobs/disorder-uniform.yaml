# Beyond the paper (docs/CROSSOVER.md): does the crossover gamma* depend on the disorder? One of
# three campaigns over the threshold distribution (jobs/disorder-*.yaml), here uniform thresholds on [0, 1) (50 % break at GLS).
# Realization r of size L draws the same uniform numbers in all three (and in the paper's
# rho = 2), so the distributions are compared on coupled samples. gamma from 0 to 9 (coarse)
# and every 0.1 around this distribution's peak (placed by a pilot at L = 65), L = 65 ... 513.
# Measured here (2 cores, 2 workers): 15, 6 and 11 minutes for rho = 1, rho = 5 and uniform;
# add realizations (the campaign extends) for smaller errors. The three with fbm-analysis:
#
#   for d in weibull1 weibull5 uniform; do mpiexec -n 3 fbm-campaign run jobs/disorder-$d.yaml; done
#   fbm-analysis crossover jobs/crossover.h5 jobs/disorder-*.h5 --out jobs/crossover-figures
name: disorder-uniform
output: disorder-uniform.h5
seed: 2026
method: auto
model: {distribution: uniform, low: 0.0, high: 1.0}
grid:
  gamma: [0.0, 0.5, 1.0, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 2.1, 2.2, 2.3, 2.4, 3.0, 4.0, 5.0, 7.0, 9.0]
  L: [65, 129, 257, 513]
  realizations: {65: 40, 129: 30, 257: 12, 513: 4}
record: {maps: 2, stress: false}
