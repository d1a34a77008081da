# A tiny demonstrations config: two short scenarios (N = 4 steps of 3 s, 2 UAVs) and the
# receding-horizon expert with a 2-step window. Generates in well under a minute on 2 cores:
#   skyrelay demos configs/demos_tiny.yaml --out runs/demos_tiny
# Used by tests/test_demos.py.
scenarios:
  files:
    - path: paper.yaml          # the paper's scenario, cut to 12 s
      name: paper_short
      seed: 0
      overrides:
        time: {horizon_s: 12.0}
        milp: {r_con_init_m: 4100.0}   # as tests/test_planner.py's short case: a chain ITM confirms
        uavs:                   # (a list is replaced as a whole) the paper's UAVs, started as in tests/test_planner.py
          - {name: uav_0, start_m: [6000.0, 4500.0, 450.0], v_min_mps: 6.0, v_max_mps: 33.0, v_cruise_mps: 25.0,
             t_p: 0.1, r_acc: [0.01, 0.01, 0.01], g_p: 0.01,
             radio: {tx_power_dbm: 27.0, gain_tx_dbi: 3.0, gain_rx_dbi: 3.0, noise_figure_db: 8.0}}
          - {name: uav_1, start_m: [6000.0, 5000.0, 450.0], v_min_mps: 6.0, v_max_mps: 25.0, v_cruise_mps: 21.0,
             t_p: 0.1, r_acc: [0.01, 0.01, 0.01], g_p: 0.01,
             radio: {tx_power_dbm: 27.0, gain_tx_dbi: 3.0, gain_rx_dbi: 3.0, noise_figure_db: 8.0}}
  sampled:
    - name: tiny
      seeds: [0]                # seed 0: 2 UAVs on the Lothian crop
      overrides: {time: {horizon_s: 12.0}}
      sampler: {n_uavs: 2, n_no_fly: [0, 1]}
expert:
  kind: receding_horizon
  horizon_steps: 2
  execute_steps: 1
  carry_radii: true
  planner: planner.yaml
  planner_overrides: {time_limit_s: 10.0, max_iterations: 4, total_time_limit_s: null, carry_over_s: 2.0}
env: {link_mode: itm}
workers: 1
backend: process
