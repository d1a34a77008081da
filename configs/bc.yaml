# Behaviour cloning of the receding-horizon expert (agents/learn/runner.py, agents/learn/bc.py):
#   skyrelay demos configs/demos.yaml --out runs/demos     # the demonstrations first (resumable)
#   skyrelay train configs/bc.yaml                         # then this; rerun the same line to resume
# Every key is a field of agents.learn.config.LearnConfig (unknown keys are rejected); paths are relative
# to this file's folder.
algo: bc
seed: 0
output_dir: runs/bc
obs_version: 2                    # the fixed-size observation (envs/relay_env.py); the demos must have it
terrain_lookahead_s: [3.0, 9.0, 27.0]
link_mode: itm                    # the env of the evaluation (and of DAgger / PPO in the other configs)
demos: {path: ../runs/demos}      # or {config: demos_tiny.yaml}: generate into <output_dir>/demos
ppo:                              # the network (the policy of an SB3 PPO model) and, for bc_ppo, PPO itself
  net_arch: [128, 128]
  log_std_init: -1.0
bc:
  loss: mse                       # on the Gaussian's mean (why: agents/learn/bc.py); or nll
  epochs: 300
  batch_size: 512
  learning_rate: 1.0e-3
  val_fraction: 0.2               # of the scenarios (never of the steps)
  patience: 20
eval: {seeds: [0], max_train_scenarios: 4, scenarios: [paper.yaml], random_baseline: true}
tensorboard: false                # true needs the tensorboard package
torch_threads: 1
