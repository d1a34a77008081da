# The relay policy: behaviour cloning of the full-horizon expert on the relay training set
# (configs/demos_relay.yaml, shipped as datasets/demos_relay), the epoch kept by flying the policy
# on validation scenarios (bc.select: rollouts; never the held-out suite's). One run per seed:
#   skyrelay train configs/bc_relay.yaml --seed 0 --output-dir runs/bc_relay_s0
# Every key is a field of agents.learn.config.LearnConfig; paths are relative to this file's folder.
algo: bc
seed: 0
output_dir: runs/bc_relay
obs_version: 2
terrain_lookahead_s: [3.0, 9.0, 27.0]
link_mode: itm
demos: {path: ../datasets/demos_relay}
ppo:
  net_arch: [128, 128]
  log_std_init: -1.0
bc:
  loss: mse
  epochs: 150
  batch_size: 512
  learning_rate: 1.0e-3
  val_fraction: 0.2               # of the scenarios (never of the steps)
  patience: 40                    # epochs since the rollout score last improved
  select: rollouts                # keep the epoch that holds the most chain-up steps when flown
  select_every: 4
  select_scenarios: 24            # validation scenarios flown per check (behind the shield, ITM links)
eval: {seeds: [0], max_train_scenarios: 4, scenarios: [paper.yaml], random_baseline: true}
tensorboard: false
torch_threads: 1
