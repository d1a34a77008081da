# The relay planner suite: bench/bench_planner_suite.py --suite configs/planner_suite_relay.yaml runs
# the planner, the placement flight and the straight-line relay heuristic on every case and checks
# the relay targets (a plan everywhere with 0 violations; at least the chain-up steps of both
# heuristics and a J under ITM no higher than theirs; converged on >= 90 %; median wall <= 120 s;
# chain-up steps against the upper bound of envs.mission.placement).
#
# Sampled cases are ScenarioSampler(SamplerConfig(n_uavs=k, terrains=[T], task="relay")).sample(seed):
# relay-task scenarios (chain down at the starts, direct link down, a placement held by step N/2,
# the relay task's chain weight), 10 for each of k = 2, 3, 4, the terrains in turn. The list is
# fixed: change it only with a note in bench/results/, so that results of different runs compare.
relay: true
planner: null          # planner settings YAML (null: the shipped defaults, what `skyrelay plan` uses)
horizon_s: null
raise_starts: false
cases:
  - {name: paper, scenario: configs/paper.yaml}
  - {name: r2_lothian_s0, n_uavs: 2, seed: 0, task: relay, terrains: [N55W003_lothian]}
  - {name: r2_pyrenees_s1, n_uavs: 2, seed: 1, task: relay, terrains: [N42E001_pyrenees]}
  - {name: r2_white_mountains_s2, n_uavs: 2, seed: 2, task: relay, terrains: [N44W072_white_mountains]}
  - {name: r2_riviera_s3, n_uavs: 2, seed: 3, task: relay, terrains: [N43E007_riviera]}
  - {name: r2_lothian_s4, n_uavs: 2, seed: 4, task: relay, terrains: [N55W003_lothian]}
  - {name: r2_pyrenees_s5, n_uavs: 2, seed: 5, task: relay, terrains: [N42E001_pyrenees]}
  - {name: r2_white_mountains_s6, n_uavs: 2, seed: 6, task: relay, terrains: [N44W072_white_mountains]}
  - {name: r2_riviera_s7, n_uavs: 2, seed: 7, task: relay, terrains: [N43E007_riviera]}
  - {name: r2_lothian_s8, n_uavs: 2, seed: 8, task: relay, terrains: [N55W003_lothian]}
  - {name: r2_pyrenees_s9, n_uavs: 2, seed: 9, task: relay, terrains: [N42E001_pyrenees]}
  - {name: r3_lothian_s0, n_uavs: 3, seed: 0, task: relay, terrains: [N55W003_lothian]}
  - {name: r3_pyrenees_s1, n_uavs: 3, seed: 1, task: relay, terrains: [N42E001_pyrenees]}
  - {name: r3_white_mountains_s2, n_uavs: 3, seed: 2, task: relay, terrains: [N44W072_white_mountains]}
  - {name: r3_riviera_s3, n_uavs: 3, seed: 3, task: relay, terrains: [N43E007_riviera]}
  - {name: r3_lothian_s4, n_uavs: 3, seed: 4, task: relay, terrains: [N55W003_lothian]}
  - {name: r3_pyrenees_s5, n_uavs: 3, seed: 5, task: relay, terrains: [N42E001_pyrenees]}
  - {name: r3_white_mountains_s6, n_uavs: 3, seed: 6, task: relay, terrains: [N44W072_white_mountains]}
  - {name: r3_riviera_s7, n_uavs: 3, seed: 7, task: relay, terrains: [N43E007_riviera]}
  - {name: r3_lothian_s8, n_uavs: 3, seed: 8, task: relay, terrains: [N55W003_lothian]}
  - {name: r3_pyrenees_s9, n_uavs: 3, seed: 9, task: relay, terrains: [N42E001_pyrenees]}
  - {name: r4_lothian_s0, n_uavs: 4, seed: 0, task: relay, terrains: [N55W003_lothian]}
  - {name: r4_pyrenees_s1, n_uavs: 4, seed: 1, task: relay, terrains: [N42E001_pyrenees]}
  - {name: r4_white_mountains_s2, n_uavs: 4, seed: 2, task: relay, terrains: [N44W072_white_mountains]}
  - {name: r4_riviera_s3, n_uavs: 4, seed: 3, task: relay, terrains: [N43E007_riviera]}
  - {name: r4_lothian_s4, n_uavs: 4, seed: 4, task: relay, terrains: [N55W003_lothian]}
  - {name: r4_pyrenees_s5, n_uavs: 4, seed: 5, task: relay, terrains: [N42E001_pyrenees]}
  - {name: r4_white_mountains_s6, n_uavs: 4, seed: 6, task: relay, terrains: [N44W072_white_mountains]}
  - {name: r4_riviera_s7, n_uavs: 4, seed: 7, task: relay, terrains: [N43E007_riviera]}
  - {name: r4_lothian_s8, n_uavs: 4, seed: 8, task: relay, terrains: [N55W003_lothian]}
  - {name: r4_pyrenees_s9, n_uavs: 4, seed: 9, task: relay, terrains: [N42E001_pyrenees]}
