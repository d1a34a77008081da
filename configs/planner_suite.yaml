# The planner benchmark suite: bench/bench_planner_suite.py runs the planner and the
# straight-line relay heuristic on every case and reports plan found, converged, wall time (model
# build / warm start / solve / ITM), J under ITM, steps with the chain up under ITM, violations and
# peak memory.
#
# Sampled cases are ScenarioSampler(SamplerConfig(n_uavs=k)).sample(seed): seeds 0-10 for each of
# k = 2, 3, 4 draw every shipped terrain (Lothian 0, 8; Pyrenees 1, 2, 4, 5, 6; White Mountains 3, 10;
# Riviera 7, 9) and carriers of 433 to 2400 MHz. The list is fixed: change it only with a note in
# bench/results/, so that results of different runs compare.
planner: null          # planner settings YAML (null: the shipped defaults, what `skyrelay plan` uses)
horizon_s: null        # a horizon (s) for every case instead of its own (null: as sampled / as in the file)
raise_starts: false    # lift UAV starts to the planner's TIN + d_TIN (only to experiment while the TIN is too high)
cases:
  - {name: paper, scenario: configs/paper.yaml}
  - {name: k2_s0, n_uavs: 2, seed: 0}
  - {name: k2_s1, n_uavs: 2, seed: 1}
  - {name: k2_s2, n_uavs: 2, seed: 2}
  - {name: k2_s3, n_uavs: 2, seed: 3}
  - {name: k2_s4, n_uavs: 2, seed: 4}
  - {name: k2_s5, n_uavs: 2, seed: 5}
  - {name: k2_s6, n_uavs: 2, seed: 6}
  - {name: k2_s7, n_uavs: 2, seed: 7}
  - {name: k2_s8, n_uavs: 2, seed: 8}
  - {name: k2_s9, n_uavs: 2, seed: 9}
  - {name: k2_s10, n_uavs: 2, seed: 10}
  - {name: k3_s0, n_uavs: 3, seed: 0}
  - {name: k3_s1, n_uavs: 3, seed: 1}
  - {name: k3_s2, n_uavs: 3, seed: 2}
  - {name: k3_s3, n_uavs: 3, seed: 3}
  - {name: k3_s4, n_uavs: 3, seed: 4}
  - {name: k3_s5, n_uavs: 3, seed: 5}
  - {name: k3_s6, n_uavs: 3, seed: 6}
  - {name: k3_s7, n_uavs: 3, seed: 7}
  - {name: k3_s8, n_uavs: 3, seed: 8}
  - {name: k3_s9, n_uavs: 3, seed: 9}
  - {name: k3_s10, n_uavs: 3, seed: 10}
  - {name: k4_s0, n_uavs: 4, seed: 0}
  - {name: k4_s1, n_uavs: 4, seed: 1}
  - {name: k4_s2, n_uavs: 4, seed: 2}
  - {name: k4_s3, n_uavs: 4, seed: 3}
  - {name: k4_s4, n_uavs: 4, seed: 4}
  - {name: k4_s5, n_uavs: 4, seed: 5}
  - {name: k4_s6, n_uavs: 4, seed: 6}
  - {name: k4_s7, n_uavs: 4, seed: 7}
  - {name: k4_s8, n_uavs: 4, seed: 8}
  - {name: k4_s9, n_uavs: 4, seed: 9}
  - {name: k4_s10, n_uavs: 4, seed: 10}
