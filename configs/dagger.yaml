# DAgger (agents/learn/dagger.py): BC on the demonstrations, then rounds of rollouts of the current
# policy whose states the receding-horizon expert labels, aggregated and retrained.
#   skyrelay train configs/dagger.yaml     # after skyrelay demos configs/demos.yaml --out runs/demos
algo: dagger
seed: 0
output_dir: runs/dagger
obs_version: 2
link_mode: itm                    # the rollouts' env: the chain judged by ITM
demos: {path: ../runs/demos}
expert:                           # the labeller (null: the demos config's expert, with demos.config)
  kind: receding_horizon
  horizon_steps: 10
  execute_steps: 5
  carry_radii: true
  planner: planner.yaml
  # solve_limits off: the planner its shipped results were made with (same cache keys and digests)
  planner_overrides: {time_limit_s: 10.0, max_iterations: 8, total_time_limit_s: 60.0, solve_limits: {enabled: false}}
ppo: {net_arch: [128, 128], log_std_init: -1.0}
bc: {loss: mse, epochs: 300, batch_size: 512, learning_rate: 1.0e-3, val_fraction: 0.2, patience: 20}
dagger:
  rounds: 4
  rollouts_per_round: 4
  label_every: 5                  # a label every 5th visited state
  expert_budget: 200              # planner calls over the run (reported: calls, seconds per label)
  retrain_epochs: 100
eval: {seeds: [0], max_train_scenarios: 4, scenarios: [paper.yaml]}
