# A quick campaign: a couple of minutes on a 2-core laptop.
#   fbm-campaign plan jobs/quick.yaml
#   mpiexec -n 3 fbm-campaign run jobs/quick.yaml
#   fbm-campaign status jobs/quick.yaml
name: quick
output: quick.h5              # relative to this file's folder
seed: 2002                    # master seed: realization r of size L uses SeedSequence([2002, L, r])
model: {rho: 2.0, sigma0: 1.0, distribution: weibull}
grid:
  gamma: [0.0, 1.0, 2.2, 3.0, 9.0]      # or {start: 1.6, stop: 2.8, step: 0.1}
  L: [17, 33]
  realizations: 8
record: {maps: 2}             # broken-fiber maps of realizations 0 and 1 per (gamma, L)
