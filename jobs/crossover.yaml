# Beyond the paper (docs/CROSSOVER.md): where the m2/m1 maximum gamma*(L) goes as L grows, and
# whether the peak sharpens like a critical point's. Weibull rho = 2 as in the paper, L = 129
# ... 1025, gamma every 0.05 from 1.8 to 2.7 around the peak gamma* = 2.22 of L <= 257. The
# realizations per L aim at gamma*(L) to within 0.02 (the thresholds are common to every gamma
# of a realization); measured: 0.023 at L = 129 and 257, 0.015 at 513, 0.012 at 1025. The
# fast method at every size, no stress sequences. About 70 minutes on two idle cores (2
# workers) when it was run (docs/CROSSOVER.md); the fast method is faster since, and the
# plan's cost model now says 1.45 core-hours:
#
#   fbm-campaign plan jobs/crossover.yaml
#   mpiexec -n 3 fbm-campaign run jobs/crossover.yaml
#   fbm-analysis crossover jobs/crossover.h5
name: crossover
output: crossover.h5
seed: 2026
method: auto
model: {distribution: weibull, rho: 2.0, sigma0: 1.0}
grid:
  gamma: {start: 1.8, stop: 2.7, step: 0.05}
  L: [129, 257, 513, 1025]
  realizations: {129: 300, 257: 150, 513: 45, 1025: 6}
record: {maps: 2, stress: false}
