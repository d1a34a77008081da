# The held-out benchmark suite of `skyrelay evaluate` (the any-task suite, v1): 24 sampled scenarios (2, 3 and 4
# UAVs on each of the four shipped terrains, two seeds each) plus the paper scenario, every method
# flown and scored by envs.mission.evaluate.score (ITM).
#   skyrelay evaluate configs/heldout.yaml --out runs/heldout [--cache runs/plan_cache] [--methods planner,bc]
# Sampler seeds 1000-1023: disjoint from every training seed (configs/demos*.yaml use 0-299, the planner
# suite 0-10; `skyrelay evaluate` checks this against every training config and reports it, as does
# tests/test_evaluate_cmd.py). The paper scenario is also one of the demonstrations (configs/demos.yaml):
# its row is reported, and it is flagged as shared in table.md. Change the list only with a note: results
# of different lists do not compare.
# Cost: the reference planner (the budget below) about 43 s a scenario, the receding-horizon expert about 103 s
# (the means of planner_wall_s and of the receding episode_compute_s in bench/results/heldout/per_scenario.csv, load about 2);
# both are cached in --cache and reused.
scenarios:
  sampled:                  # missions of 150 s (N = 50 steps of 3 s), the paper scenario's template otherwise
    - {name: k2_lothian, seeds: [1000, 1001], sampler: {n_uavs: 2, terrains: [N55W003_lothian]}}
    - {name: k2_riviera, seeds: [1002, 1003], sampler: {n_uavs: 2, terrains: [N43E007_riviera]}}
    - {name: k2_pyrenees, seeds: [1004, 1005], sampler: {n_uavs: 2, terrains: [N42E001_pyrenees]}}
    - {name: k2_white_mountains, seeds: [1006, 1007], sampler: {n_uavs: 2, terrains: [N44W072_white_mountains]}}
    - {name: k3_lothian, seeds: [1008, 1009], sampler: {n_uavs: 3, terrains: [N55W003_lothian]}}
    - {name: k3_riviera, seeds: [1010, 1011], sampler: {n_uavs: 3, terrains: [N43E007_riviera]}}
    - {name: k3_pyrenees, seeds: [1012, 1013], sampler: {n_uavs: 3, terrains: [N42E001_pyrenees]}}
    - {name: k3_white_mountains, seeds: [1014, 1015], sampler: {n_uavs: 3, terrains: [N44W072_white_mountains]}}
    - {name: k4_lothian, seeds: [1016, 1017], sampler: {n_uavs: 4, terrains: [N55W003_lothian]}}
    - {name: k4_riviera, seeds: [1018, 1019], sampler: {n_uavs: 4, terrains: [N43E007_riviera]}}
    - {name: k4_pyrenees, seeds: [1020, 1021], sampler: {n_uavs: 4, terrains: [N42E001_pyrenees]}}
    - {name: k4_white_mountains, seeds: [1022, 1023], sampler: {n_uavs: 4, terrains: [N44W072_white_mountains]}}
  files:
    - {path: paper.yaml, name: paper, seed: 0}
# The reference: the full-horizon planner with the budget of the demonstrations' expert
# (configs/demos_reference.yaml: 10 s solves, no new solve after 60 s; the shipped settings allow
# 30 s and 300 s). `overrides: {}` benchmarks against the shipped settings instead.
# solve_limits off: the planner its shipped results were made with (same cache keys and digests)
planner: {settings: planner.yaml, overrides: {time_limit_s: 10.0, total_time_limit_s: 60.0, carry_over_s: 3.0, solve_limits: {enabled: false}}}
expert:                     # the receding-horizon expert (as configs/demos.yaml)
  kind: receding_horizon
  horizon_steps: 10
  execute_steps: 5
  carry_radii: true
  planner: planner.yaml
  # solve_limits off: the planner its shipped results were made with (same cache keys and digests)
  planner_overrides: {time_limit_s: 10.0, max_iterations: 8, total_time_limit_s: 60.0, solve_limits: {enabled: false}}
methods:
  - {name: planner, kind: planner}
  - {name: receding, kind: receding}
  - {name: straight_line, kind: straight_line}
  - {name: hover, kind: hover}
  - {name: random, kind: random, seeds: [0, 1, 2]}
  # learned policies, one checkpoint per training seed (policy.zip + policy.json, agents/policy_io.py); the
  # shipped ones (agents/data/checkpoints/) come from configs/bc_headline.yaml, dagger_headline.yaml and
  # bc_ppo_headline.yaml (dagger_sr: dagger_shield_headline.yaml) on the reference training set (configs/demos_reference.yaml), and ppo_v2.yaml (PPO from
  # scratch on the paper scenario, proxy links), each with --seed 0, 1, 2
  - {name: bc, kind: policy, checkpoints: [../agents/data/checkpoints/bc_s0, ../agents/data/checkpoints/bc_s1, ../agents/data/checkpoints/bc_s2]}
  - {name: dagger, kind: policy, checkpoints: [../agents/data/checkpoints/dagger_s0, ../agents/data/checkpoints/dagger_s1, ../agents/data/checkpoints/dagger_s2]}
  - {name: ppo, kind: policy, checkpoints: [../agents/data/checkpoints/ppo_s0, ../agents/data/checkpoints/ppo_s1, ../agents/data/checkpoints/ppo_s2]}
  - {name: bc_ppo, kind: policy, checkpoints: [../agents/data/checkpoints/bc_ppo_s0, ../agents/data/checkpoints/bc_ppo_s1, ../agents/data/checkpoints/bc_ppo_s2]}
  # DAgger with its rollouts behind the shield (configs/dagger_shield_headline.yaml), flown without and with it
  - {name: dagger_sr, kind: policy, checkpoints: [../agents/data/checkpoints/dagger_sr_s0, ../agents/data/checkpoints/dagger_sr_s1, ../agents/data/checkpoints/dagger_sr_s2]}
  # the same behind the safety shield (envs/safety.py: an unsafe action is replaced by the nearest safe one;
  # its cost is in the compute per decision)
  - {name: straight_line_shield, kind: straight_line, shield: true}
  - {name: bc_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/bc_s0, ../agents/data/checkpoints/bc_s1, ../agents/data/checkpoints/bc_s2]}
  - {name: dagger_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/dagger_s0, ../agents/data/checkpoints/dagger_s1, ../agents/data/checkpoints/dagger_s2]}
  - {name: dagger_sr_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/dagger_sr_s0, ../agents/data/checkpoints/dagger_sr_s1, ../agents/data/checkpoints/dagger_sr_s2]}
  - {name: ppo_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/ppo_s0, ../agents/data/checkpoints/ppo_s1, ../agents/data/checkpoints/ppo_s2]}
  - {name: bc_ppo_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/bc_ppo_s0, ../agents/data/checkpoints/bc_ppo_s1, ../agents/data/checkpoints/bc_ppo_s2]}
env: {link_mode: itm}
stats: {confidence: 0.95, n_boot: 2000, seed: 0}
trajectory_plots: 4         # traj_<scenario>.png for the first four scenarios
plot_methods: [bc, bc_shield, dagger_shield, straight_line_shield]   # drawn beside the planner (null: the policies)
shared_scenarios: [file-paper]   # every learned policy also trained on the paper scenario: its rows are marked, not refused
training_configs: null      # null: configs/demos*.yaml, *train*, bc*, dagger*, ppo*, planner_suite*
