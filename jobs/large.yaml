# Beyond the paper: L up to 2049, where the crossover in gamma can be located more precisely
# than the paper could ("limited precision of calculations" at L <= 257). Every size here
# runs the fast method (method: auto takes it from L = 65 up; see bench/README.md). One core
# takes about 18 s for a realization at L = 1025 (an Intel Xeon) and 1.3 to 3.3 minutes at
# L = 2049 (an AMD EPYC: 2.6 minutes at gamma = 2.2 alone; beside other work 1.3 at gamma =
# 3, 2.3 at gamma = 9, 3.3 at gamma = 1; 2 s at gamma = 0), so the 2049 row alone is about 2
# core-hours: a cluster's job (`fbm-campaign plan jobs/large.yaml` says 2.2 of 3.65, since
# its cost model takes the slowest gamma at each size but 0). L = 4097 is not here: a
# realization there took 34 minutes at gamma = 2.2 on the EPYC beside another, 38 alone on a
# slow day, and at most 3.45 GiB (bench/README.md); by the cost model's 24 minutes a row of 4
# realizations at 13 gammas but 0 is about 21 core-hours. Sizes 2^k run faster than 2^k + 1
# (2049 = 3 x 683 and 4097 = 17 x 241 make the transforms 3 times dearer): 1.15 times at
# 1024, 1.2 to 1.6 at 2048 on a noisy day (bench/README.md, "The lattice's size").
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
