# The relay policy, then DAgger: behaviour cloning on the relay training set (datasets/demos_relay;
# the epoch kept by rollouts on validation scenarios), then rounds in which the receding-horizon
# expert labels the states the policy visits. The labeller plans 10-step windows on the relay task
# (its chain weight and placement anchor come with the scenario); report.json's
# dagger.label_chain_fraction says how often its window plans hold the chain under ITM.
#   skyrelay train configs/dagger_relay.yaml --seed 0 --output-dir runs/dagger_relay_s0
algo: dagger
seed: 0
output_dir: runs/dagger_relay
obs_version: 2
terrain_lookahead_s: [3.0, 9.0, 27.0]
link_mode: itm
demos: {path: ../datasets/demos_relay}
expert:                           # the labeller: a label is the first action of a 10-step window
  kind: receding_horizon
  horizon_steps: 10
  execute_steps: 1
  carry_radii: true
  planner: planner.yaml
  # solve_limits off: the planner its shipped results were made with (same cache keys and digests)
  planner_overrides: {time_limit_s: 3.0, max_iterations: 2, total_time_limit_s: 6.0, carry_over_s: 0.0, solve_limits: {enabled: false}}
ppo: {net_arch: [128, 128], log_std_init: -1.0}
bc: {loss: mse, epochs: 150, batch_size: 512, learning_rate: 1.0e-3, val_fraction: 0.2, patience: 40,
     select: rollouts, select_every: 4, select_scenarios: 24}
dagger:
  rounds: 2
  rollouts_per_round: 4
  label_every: 2
  expert_budget: 60
  retrain_epochs: 100
  label_weight: 3
  shield: true                    # label the states the shielded policy visits (it is evaluated shielded)
eval: {seeds: [0], max_train_scenarios: 4, scenarios: [paper.yaml], random_baseline: true}
tensorboard: false
torch_threads: 1
