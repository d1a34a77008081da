# A tiny held-out suite for the tests (tests/test_evaluate_cmd.py): two short scenarios (N = 4 steps of
# 3 s, 2 UAVs) and planner settings that finish in seconds. Evaluates in well under a minute:
#   skyrelay evaluate configs/heldout_tiny.yaml --out runs/heldout_tiny
# Sampler seed 1002 is outside every training config's seeds (checked by `skyrelay evaluate`).
scenarios:
  sampled:
    - name: tiny
      seeds: [1002]
      overrides: {time: {horizon_s: 12.0}}
      sampler: {n_uavs: 2, n_no_fly: [0, 1]}
  files:
    - path: paper.yaml          # the paper's scenario cut to 12 s, started as in tests/test_planner.py
      name: paper_short
      seed: 0
      overrides:
        time: {horizon_s: 12.0}
        milp: {r_con_init_m: 4100.0}
        uavs:
          - {name: uav_0, start_m: [6000.0, 4500.0, 450.0], v_min_mps: 6.0, v_max_mps: 33.0, v_cruise_mps: 25.0,
             t_p: 0.1, r_acc: [0.01, 0.01, 0.01], g_p: 0.01,
             radio: {tx_power_dbm: 27.0, gain_tx_dbi: 3.0, gain_rx_dbi: 3.0, noise_figure_db: 8.0}}
          - {name: uav_1, start_m: [6000.0, 5000.0, 450.0], v_min_mps: 6.0, v_max_mps: 25.0, v_cruise_mps: 21.0,
             t_p: 0.1, r_acc: [0.01, 0.01, 0.01], g_p: 0.01,
             radio: {tx_power_dbm: 27.0, gain_tx_dbi: 3.0, gain_rx_dbi: 3.0, noise_figure_db: 8.0}}
planner: {settings: planner.yaml, overrides: {time_limit_s: 10.0, max_iterations: 4, carry_over_s: 2.0}}
expert:
  kind: receding_horizon
  horizon_steps: 2
  execute_steps: 1
  carry_radii: true
  planner: planner.yaml
  planner_overrides: {time_limit_s: 10.0, max_iterations: 4, carry_over_s: 2.0}
methods:
  - {name: planner, kind: planner}
  - {name: receding, kind: receding}
  - {name: straight_line, kind: straight_line}
  - {name: hover, kind: hover}
  - {name: random, kind: random, seeds: [0, 1]}
env: {link_mode: itm}
stats: {confidence: 0.95, n_boot: 200, seed: 0}
trajectory_plots: 1
