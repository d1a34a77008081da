# The headline policy: behaviour cloning of the full-horizon expert on the reference
# training set (configs/demos_reference.yaml), one run per training seed (--seed 0, 1, 2):
#   skyrelay demos configs/demos_reference.yaml --out runs/demos_reference
#   skyrelay train configs/bc_headline.yaml --seed 0 --output-dir runs/bc_headline_s0
# Every key is a field of agents.learn.config.LearnConfig; paths are relative to this file's folder.
algo: bc
seed: 0
output_dir: runs/bc_headline
obs_version: 2
terrain_lookahead_s: [3.0, 9.0, 27.0]
link_mode: itm
demos: {path: ../runs/demos_reference}
ppo:
  net_arch: [128, 128]
  log_std_init: -1.0
bc:
  loss: mse
  epochs: 200
  batch_size: 512
  learning_rate: 1.0e-3
  val_fraction: 0.2               # of the scenarios (never of the steps)
  patience: 20
eval: {seeds: [0], max_train_scenarios: 4, scenarios: [paper.yaml], random_baseline: true}
tensorboard: false
torch_threads: 1
