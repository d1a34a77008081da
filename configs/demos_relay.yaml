# The relay training set: the full-horizon expert (Algorithm 3 with its anchored phase and the
# relay heuristic's fallback) on relay-task scenarios (envs.mission.relay_task: chain down at the
# starts, direct link down, a placement held by step N/2; the relay task's chain weight) with 2-4
# UAVs on each shipped terrain, plus the paper scenario. Training seeds 0-299 (75 per terrain);
# the held-out relay suite (configs/heldout_relay.yaml) uses seeds from 2000 on.
#   skyrelay demos configs/demos_relay.yaml --out datasets/demos_relay --workers 2
# Rerun the same command to resume; a scenario whose expert fails is recorded with its reason.
# Budget per scenario: solves of at most 10 s, no new solve after 60 s (the shipped settings
# otherwise), as the reference set's expert.
scenarios:
  files:
    - path: paper.yaml
      name: paper
      seed: 0
  sampled:
    - name: lothian
      seeds: {start: 0, stop: 75}
      sampler: {n_uavs: [2, 4], n_no_fly: [0, 3], terrains: [N55W003_lothian], task: relay}
    - name: pyrenees
      seeds: {start: 75, stop: 150}
      sampler: {n_uavs: [2, 4], n_no_fly: [0, 3], terrains: [N42E001_pyrenees], task: relay}
    - name: white_mountains
      seeds: {start: 150, stop: 225}
      sampler: {n_uavs: [2, 4], n_no_fly: [0, 3], terrains: [N44W072_white_mountains], task: relay}
    - name: riviera
      seeds: {start: 225, stop: 300}
      sampler: {n_uavs: [2, 4], n_no_fly: [0, 3], terrains: [N43E007_riviera], task: relay}
expert:
  kind: full_horizon
  planner: planner.yaml
  # solve_limits off: the planner its shipped results were made with (same cache keys and digests)
  planner_overrides: {time_limit_s: 10.0, total_time_limit_s: 60.0, carry_over_s: 3.0, solve_limits: {enabled: false}}
env: {link_mode: itm, obs_version: 2}
workers: 1
backend: process
ray: {address: null, max_retries: 3, num_cpus_per_task: null}
