# Beyond the paper (docs/CROSSOVER.md): does the crossover gamma* depend on the disorder? One of
# three campaigns over the threshold distribution (jobs/disorder-*.yaml), here Weibull rho = 1 (exponential thresholds; at GLS 63 % of the fibers break, past site percolation's 59 %).
# Realization r of size L draws the same uniform numbers in all three (and in the paper's
# rho = 2), so the distributions are compared on coupled samples. gamma from 0 to 9 (coarse)
# and every 0.1 around this distribution's peak (placed by a pilot at L = 65), L = 65 ... 513.
# Measured here (2 cores, 2 workers): 15, 6 and 11 minutes for rho = 1, rho = 5 and uniform;
# add realizations (the campaign extends) for smaller errors. The three with fbm-analysis:
#
#   for d in weibull1 weibull5 uniform; do mpiexec -n 3 fbm-campaign run jobs/disorder-$d.yaml; done
#   fbm-analysis crossover jobs/crossover.h5 jobs/disorder-*.h5 --out jobs/crossover-figures
name: disorder-weibull1
output: disorder-weibull1.h5
seed: 2026
method: auto
model: {distribution: weibull, rho: 1.0, sigma0: 1.0}
grid:
  gamma: [0.0, 0.5, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 2.2, 3.0, 4.0, 5.0, 7.0, 9.0]
  L: [65, 129, 257, 513]
  realizations: {65: 40, 129: 30, 257: 12, 513: 4}
record: {maps: 2, stress: false}
