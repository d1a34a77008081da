# Shared-parameter PPO (agents/train_ppo.py): `python -m agents.train_ppo --config configs/ppo.yaml`.
# Every key is a field of agents.train_ppo.TrainConfig (unknown keys are rejected).
total_timesteps: 200000     # SB3 timesteps = environment steps x n_p (2 UAVs: 100k env steps, 2000 episodes)
n_envs: 4                   # parallel environment copies; SB3 slots = n_envs x n_p (one per UAV)
seed: 0                     # PPO(seed=...) and the env copies' reset seeds (copy e gets seed + e)
link_mode: proxy            # "proxy": the MILP's distance model (fast); "itm": Longley-Rice on every hop
scenario: null              # scenario YAML; null = the paper's (configs/paper.yaml)
itm_diagnostics: false      # proxy mode only: also run ITM every step for the infos (slower)
randomize_starts: 0.0       # radius (m) of seeded start perturbations; 0 = the scenario's starts
vec_backend: native         # "native" (agents.vec_env.RelayVecEnv) or "supersuit"
normalize_reward: true      # train on VecNormalize-scaled rewards (observations untouched)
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
output_dir: runs/ppo        # model.zip, learning_curve.png, returns.json, config.yaml
eval_seeds: [0, 1, 2]       # final policy scored by envs.mission.evaluate.score, one episode per seed
eval_link_mode: itm         # the evaluation environment's link mode (scores carry ITM and proxy either way)
torch_threads: 1
device: cpu
progress: true              # tqdm bar (SB3's own bar needs `rich`)
moving_average: 20          # episodes in the learning curve's moving average
