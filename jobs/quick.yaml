# A quick campaign: under a minute on a 2-core laptop (`make demo` runs it).
#
#   fbm-campaign plan jobs/quick.yaml                 # what it will do, core-hours, file size
#   mpiexec -n 3 fbm-campaign run jobs/quick.yaml     # rank 0 manages, 2 workers
#   fbm-campaign status jobs/quick.yaml               # done / pending / failed per (gamma, L)
#
# Schema (every key; paths are relative to this file's folder):
#   name          a word: letters, digits, _ . + -
#   output        the campaign file (.h5); its manifest, log and progress files sit beside it
#   seed          master seed >= 0: realization r of size L draws its thresholds from
#                 SeedSequence([seed, L, r]), the same for every gamma (common random numbers)
#   model         rho (Weibull shape > 0, default 2), sigma0 (scale > 0, default 1),
#                 distribution (weibull, the default and for now the only one)
#   grid          gamma: a list, or {start, stop, step} (stop included);
#                 L: a list of sizes >= 2; realizations: a count >= 1
#   record        maps: broken-fiber maps kept per (gamma, L), those of realizations 0..maps-1
#                 (default 0); stress: keep every task's avalanche-stress sequence (default true)
#   method        the simulator's algorithm: auto (default: the faster for each L), direct or
#                 fast (sim.simulate); every result row records the one that made it
# Histograms of avalanche sizes, lifetimes and cluster sizes are always kept. Adding gamma
# values, sizes or realizations later extends the campaign; changing seed, model or record
# is refused, since finished tasks would then mean something else.
name: quick
output: quick.h5
seed: 2002
model: {rho: 2.0, sigma0: 1.0, distribution: weibull}
grid:
  gamma: [0.0, 1.0, 1.5, 2.0, 2.2, 2.5, 3.0, 5.0, 9.0]
  L: [17, 33, 65]
  realizations: 16
record: {maps: 2}
