# The reference training set: the full-horizon expert (Algorithm 3 with link floors) on
# sampled scenarios with 2-4 UAVs over every shipped terrain, plus the paper scenario. Training
# seeds 0-299; the held-out suite (configs/heldout.yaml) uses seeds from 1000 on.
#   skyrelay demos configs/demos_reference.yaml --out datasets/demos_reference --workers 2
# Rerun the same command to resume; a scenario whose expert fails is recorded with its reason.
# datasets/demos_reference ships the paper episode and seeds 0-143 (145 episodes, 19.4 MB, under the
# 20 MB limit of a shipped set; its STATS.md), generated at commit 108fec1 (the planner with its anchored phase) as the
# start of the whole set: the same command on that folder resumes it towards all 301 (about 63 s an
# episode a worker, bench/results/demos_reference_full.md).
# Budget per scenario: solves of at most 10 s, no new solve after 60 s (the shipped planner
# settings otherwise): a demonstration is the plan the planner returns within that budget, and
# its expert status (converged / no_chain / time_budget ...) is in the manifest to filter on.
scenarios:
  files:
    - path: paper.yaml
      name: paper
      seed: 0
  sampled:
    - name: mixed
      seeds: {start: 0, stop: 300}
      sampler:
        n_uavs: [2, 4]
        n_no_fly: [0, 3]
expert:
  kind: full_horizon
  planner: planner.yaml
  # solve_limits off: the planner its shipped results were made with (same cache keys and digests)
  planner_overrides: {time_limit_s: 10.0, total_time_limit_s: 60.0, carry_over_s: 3.0, solve_limits: {enabled: false}}
env: {link_mode: itm, obs_version: 2}
workers: 1
backend: process
ray: {address: null, max_retries: 3, num_cpus_per_task: null}
