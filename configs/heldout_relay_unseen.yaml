# The unseen-terrain split of the held-out relay suite: its 12 White Mountains scenarios (4 seeds x
# 2, 3, 4 UAVs; the same seeds and planner settings as configs/heldout_relay.yaml, so the two share
# their cache entries), for policies trained on the other three terrains (configs/bc_relay_unseen.yaml).
#   skyrelay evaluate configs/heldout_relay_unseen.yaml --out runs/heldout_relay_unseen [--cache DIR]
scenarios:
  sampled:
    - {name: r2_white_mountains, seeds: [2012, 2013, 2014, 2015], sampler: {n_uavs: 2, terrains: [N44W072_white_mountains], task: relay}}
    - {name: r3_white_mountains, seeds: [2028, 2029, 2030, 2031], sampler: {n_uavs: 3, terrains: [N44W072_white_mountains], task: relay}}
    - {name: r4_white_mountains, seeds: [2044, 2045, 2046, 2047], sampler: {n_uavs: 4, terrains: [N44W072_white_mountains], task: relay}}
# solve_limits off: the planner its shipped results were made with (same cache keys and digests)
planner: {settings: planner.yaml, overrides: {time_limit_s: 10.0, total_time_limit_s: 60.0, carry_over_s: 3.0, solve_limits: {enabled: false}}}
methods:
  - {name: planner, kind: planner}
  - {name: placement, kind: placement}
  - {name: straight_line, kind: straight_line}
  - {name: hover, kind: hover}
  - {name: random, kind: random, seeds: [0, 1, 2]}
  # BC trained without White Mountains (configs/bc_relay_unseen.yaml), and on all four terrains (configs/bc_relay.yaml)
  - {name: bc_unseen_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/relay/bc_relay_unseen_s0, ../agents/data/checkpoints/relay/bc_relay_unseen_s1, ../agents/data/checkpoints/relay/bc_relay_unseen_s2]}
  - {name: bc_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/relay/bc_relay_s0, ../agents/data/checkpoints/relay/bc_relay_s1, ../agents/data/checkpoints/relay/bc_relay_s2]}
  - {name: dagger_shield, kind: policy, shield: true, checkpoints: [../agents/data/checkpoints/relay/dagger_relay_s0, ../agents/data/checkpoints/relay/dagger_relay_s1, ../agents/data/checkpoints/relay/dagger_relay_s2]}
env: {link_mode: itm}
stats: {confidence: 0.95, n_boot: 2000, seed: 0}
trajectory_plots: 2
plot_methods: null
training_configs: null
