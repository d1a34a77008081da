# PPO initialised from the relay BC (configs/bc_relay.yaml's settings: the relay training set,
# datasets/demos_relay, the BC epoch kept by rollouts on validation scenarios), kept near the
# expert early by a decaying BC term and a value warm-up.
#   skyrelay train configs/bc_ppo_relay.yaml --seed 0 --output-dir runs/bc_ppo_relay_s0
algo: bc_ppo
seed: 0
output_dir: runs/bc_ppo_relay
obs_version: 2
link_mode: itm
demos: {path: ../datasets/demos_relay}
ppo:                              # stable_baselines3.PPO arguments; the network is BC's
  learning_rate: 1.0e-4
  n_steps: 256
  batch_size: 256
  n_epochs: 5
  gamma: 0.99
  net_arch: [128, 128]
  log_std_init: -1.0              # BC (mse) keeps it: PPO's initial exploration, std 0.37 of V_max
bc: {loss: mse, epochs: 150, batch_size: 512, learning_rate: 1.0e-3, val_fraction: 0.2, patience: 40,
     select: rollouts, select_every: 4, select_scenarios: 24}
rl:
  total_timesteps: 100000
  n_envs: 4                       # copy e flies training scenario e mod S (scenarios of one fleet size)
  normalize_reward: true
  checkpoint_every: 10000
  anchor:                         # both off: bc_coef: 0, vf_warmup_timesteps: 0
    bc_coef: 1.0
    bc_decay: 0.95
    bc_steps: 8
    bc_batch_size: 256
    vf_warmup_timesteps: 8192
eval: {seeds: [0], max_train_scenarios: 4, scenarios: [paper.yaml]}
