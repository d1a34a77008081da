# Shared-parameter PPO from scratch on the paper scenario: `skyrelay train configs/ppo.yaml`, and
# what `skyrelay train` without a CONFIG runs (this file ships as package data, agents/data/ppo.yaml).
# Every key is a field of agents.learn.config.LearnConfig (unknown keys are rejected).
algo: ppo
seed: 0                     # PPO(seed=...) and the env copies' reset seeds (copy e gets seed + e)
output_dir: runs/ppo        # policy.zip, policy.json, learning_curve.png, report.json, config.yaml, checkpoint/
obs_version: 2
link_mode: proxy            # "proxy": the MILP's distance model (fast); "itm": Longley-Rice on every hop
ppo:                        # stable_baselines3.PPO arguments
  learning_rate: 3.0e-4
  n_steps: 256              # per slot per rollout: 256 x 8 slots = 2048 transitions
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
  net_arch: [64, 64]
  log_std_init: 0.0
rl:
  total_timesteps: 200000   # SB3 timesteps = environment steps x n_p (2 UAVs: 100k env steps, 2000 episodes)
  n_envs: 4                 # parallel environment copies; SB3 slots = n_envs x n_p (one per UAV)
  normalize_reward: true    # train on VecNormalize-scaled rewards (observations untouched)
  scenarios: null           # scenario YAMLs; null = the paper's (configs/paper.yaml)
  checkpoint_every: 20000
eval:                       # the final policy scored by envs.mission.evaluate.score, one episode per seed
  seeds: [0, 1, 2]
  scenarios: []
torch_threads: 1
progress: true              # tqdm bar
