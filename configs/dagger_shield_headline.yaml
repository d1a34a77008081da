# DAgger as configs/dagger_headline.yaml, its rollouts flown behind the safety shield
# (envs/safety.py; agents/learn/dagger.py): the episodes run to their end, and the states labelled are the
# ones the shielded policy visits, as in the `*_shield` rows of `skyrelay evaluate`. The labels stay
# the expert's and the policy trained is the unshielded one. One run per training seed:
#   skyrelay demos configs/demos_reference.yaml --out runs/demos_reference
#   skyrelay train configs/dagger_shield_headline.yaml --seed 0 --output-dir runs/dagger_shield_headline_s0
# The shipped dagger_sr_s0..2 (agents/data/checkpoints/) were trained with it at commit 5a3e70f, with the
# shield before its repair pass (envs/safety.py; docs/decisions.md): a rerun flies the repaired shield.
algo: dagger
seed: 0
output_dir: runs/dagger_shield_headline
obs_version: 2
terrain_lookahead_s: [3.0, 9.0, 27.0]
link_mode: itm
demos: {path: ../runs/demos_reference}
expert:                           # the labeller: short windows, one step taken (a label is its first action)
  kind: receding_horizon
  horizon_steps: 6
  execute_steps: 1
  carry_radii: true
  planner: planner.yaml
  # solve_limits off: the planner its shipped results were made with (same cache keys and digests)
  planner_overrides: {time_limit_s: 3.0, max_iterations: 2, total_time_limit_s: 6.0, carry_over_s: 0.0, solve_limits: {enabled: false}}
ppo: {net_arch: [128, 128], log_std_init: -1.0}
bc: {loss: mse, epochs: 200, batch_size: 512, learning_rate: 1.0e-3, val_fraction: 0.2, patience: 20}
dagger:
  rounds: 2
  rollouts_per_round: 4
  label_every: 2
  expert_budget: 60
  retrain_epochs: 100
  label_weight: 3
  shield: true                    # rollouts behind the safety shield (envs/safety.py): the states the shielded policy visits
eval: {seeds: [0], max_train_scenarios: 4, scenarios: [paper.yaml], random_baseline: true}
tensorboard: false
torch_threads: 1
