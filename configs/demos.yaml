# Expert demonstrations for the learning half (DESIGN.md): sampled scenarios with 2-4 UAVs over
# every shipped terrain, plus the paper scenario, flown by the receding-horizon expert.
#   skyrelay demos configs/demos.yaml --out runs/demos --workers 2
#   RAY_ADDRESS=HEAD:6379 skyrelay demos configs/demos.yaml --out runs/demos --backend ray
# Rerun the same command to resume after an interruption. The window (horizon_steps,
# execute_steps) is the receding expert's: bench/bench_expert_labels.py measures its label times and
# its gap to the full-horizon expert's J on the planner suite.
scenarios:
  sampled:
    - name: mixed
      seeds: {start: 0, stop: 300}
      sampler:
        n_uavs: [2, 4]
        n_no_fly: [0, 3]
  files:
    - path: paper.yaml
      name: paper
      seed: 0
expert:
  kind: receding_horizon
  horizon_steps: 10
  execute_steps: 5
  carry_radii: true
  planner: planner.yaml
  # solve_limits off: the planner its shipped results were made with (same cache keys and digests)
  planner_overrides: {time_limit_s: 10.0, max_iterations: 8, total_time_limit_s: 60.0, solve_limits: {enabled: false}}
env: {link_mode: itm}
workers: 2
backend: process
ray: {address: null, max_retries: 3, num_cpus_per_task: null}
