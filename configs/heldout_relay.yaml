# The held-out relay suite of `skyrelay evaluate`: 48 relay-task scenarios (envs.mission.relay_task:
# chain down at the starts, direct link down, a placement held by step N/2, the relay task's chain
# weight): 4 seeds x 3 fleet sizes (2, 3, 4 UAVs) x 4 terrains, plus the paper scenario.
#   skyrelay evaluate configs/heldout_relay.yaml --out runs/heldout_relay [--cache runs/plan_cache]
#       [--backend process|ray --workers N]   (the planner's 49 solves in parallel; cached, resumable)
# Sampler seeds 2000-2047: disjoint from every training seed (configs/demos*.yaml use 0-299, the
# planner suites 0-10; `skyrelay evaluate` checks this against every training config). The paper
# scenario is also a demonstration: its row is flagged as shared in table.md.
scenarios:
  sampled:
    - {name: r2_lothian, seeds: [2000, 2001, 2002, 2003], sampler: {n_uavs: 2, terrains: [N55W003_lothian], task: relay}}
    - {name: r2_riviera, seeds: [2004, 2005, 2006, 2007], sampler: {n_uavs: 2, terrains: [N43E007_riviera], task: relay}}
    - {name: r2_pyrenees, seeds: [2008, 2009, 2010, 2011], sampler: {n_uavs: 2, terrains: [N42E001_pyrenees], task: relay}}
    - {name: r2_white_mountains, seeds: [2012, 2013, 2014, 2015], sampler: {n_uavs: 2, terrains: [N44W072_white_mountains], task: relay}}
    - {name: r3_lothian, seeds: [2016, 2017, 2018, 2019], sampler: {n_uavs: 3, terrains: [N55W003_lothian], task: relay}}
    - {name: r3_riviera, seeds: [2020, 2021, 2022, 2023], sampler: {n_uavs: 3, terrains: [N43E007_riviera], task: relay}}
    - {name: r3_pyrenees, seeds: [2024, 2025, 2026, 2027], sampler: {n_uavs: 3, terrains: [N42E001_pyrenees], task: relay}}
    - {name: r3_white_mountains, seeds: [2028, 2029, 2030, 2031], sampler: {n_uavs: 3, terrains: [N44W072_white_mountains], task: relay}}
    - {name: r4_lothian, seeds: [2032, 2033, 2034, 2035], sampler: {n_uavs: 4, terrains: [N55W003_lothian], task: relay}}
    - {name: r4_riviera, seeds: [2036, 2037, 2038, 2039], sampler: {n_uavs: 4, terrains: [N43E007_riviera], task: relay}}
    - {name: r4_pyrenees, seeds: [2040, 2041, 2042, 2043], sampler: {n_uavs: 4, terrains: [N42E001_pyrenees], task: relay}}
    - {name: r4_white_mountains, seeds: [2044, 2045, 2046, 2047], sampler: {n_uavs: 4, terrains: [N44W072_white_mountains], task: relay}}
  files:
    - {path: paper.yaml, name: paper, seed: 0}
# The reference: the full-horizon planner with the budget of the demonstrations' expert.
# solve_limits off: the planner its shipped results were made with (same cache keys and digests)
planner: {settings: planner.yaml, overrides: {time_limit_s: 10.0, total_time_limit_s: 60.0, carry_over_s: 3.0, solve_limits: {enabled: false}}}
expert:
  kind: receding_horizon
  horizon_steps: 10
  execute_steps: 5
  carry_radii: true
  planner: planner.yaml
  # solve_limits off: the planner its shipped results were made with (same cache keys and digests)
  planner_overrides: {time_limit_s: 10.0, max_iterations: 8, total_time_limit_s: 60.0, solve_limits: {enabled: false}}
methods:
  - {name: planner, kind: planner}
  - {name: placement, kind: placement}
  - {name: straight_line, kind: straight_line}
  - {name: hover, kind: hover}
  - {name: random, kind: random, seeds: [0, 1, 2]}
  - {name: straight_line_shield, kind: straight_line, shield: true}
  # the relay policies (configs/bc_relay.yaml, dagger_relay.yaml, bc_ppo_relay.yaml), each with --seed 0, 1, 2,
  # flown without and with the safety shield (envs/safety.py)
  - {name: bc, kind: policy, checkpoints: [../agents/data/checkpoints/relay/bc_relay_s0, ../agents/data/checkpoints/relay/bc_relay_s1, ../agents/data/checkpoints/relay/bc_relay_s2]}
  - {name: dagger, kind: policy, checkpoints: [../agents/data/checkpoints/relay/dagger_relay_s0, ../agents/data/checkpoints/relay/dagger_relay_s1, ../agents/data/checkpoints/relay/dagger_relay_s2]}
  - {name: bc_ppo, kind: policy, checkpoints: [../agents/data/checkpoints/relay/bc_ppo_relay_s0, ../agents/data/checkpoints/relay/bc_ppo_relay_s1, ../agents/data/checkpoints/relay/bc_ppo_relay_s2]}
  - {name: bc_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/relay/bc_relay_s0, ../agents/data/checkpoints/relay/bc_relay_s1, ../agents/data/checkpoints/relay/bc_relay_s2]}
  - {name: dagger_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/relay/dagger_relay_s0, ../agents/data/checkpoints/relay/dagger_relay_s1, ../agents/data/checkpoints/relay/dagger_relay_s2]}
  - {name: bc_ppo_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/relay/bc_ppo_relay_s0, ../agents/data/checkpoints/relay/bc_ppo_relay_s1, ../agents/data/checkpoints/relay/bc_ppo_relay_s2]}
env: {link_mode: itm}
stats: {confidence: 0.95, n_boot: 2000, seed: 0}
trajectory_plots: 4
plot_methods: null
shared_scenarios: [file-paper]   # every learned policy also trained on the paper scenario: its rows are marked, not refused
training_configs: null
