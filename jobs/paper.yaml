# The grid of Hidalgo, Moreno, Kun & Herrmann, PRE 65, 046148 (2002): L = 33 ... 257,
# gamma from 0 to 9, dense between 1.5 and 3, 50 realizations each.
# About 0.16 core-hours with method auto, the default (1.1 with the direct method alone):
# `fbm-campaign plan jobs/paper.yaml`.
#
#   sbatch jobs/slurm.sbatch jobs/paper.yaml
name: paper
output: paper.h5
seed: 2002
model: {rho: 2.0, sigma0: 1.0, distribution: weibull}
grid:
  gamma: [0.0, 0.5, 1.0, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 2.1, 2.2, 2.3, 2.4, 2.5, 2.6, 2.7,
          2.8, 2.9, 3.0, 4.0, 5.0, 7.0, 9.0]
  L: [33, 65, 129, 257]
  realizations: 50
record: {maps: 2}
