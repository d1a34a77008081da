# PPO from scratch through skyrelay train CONFIG (observation version 2, checkpoints, the same
# evaluation as bc / dagger / bc_ppo), on the scenario file paper.yaml. configs/ppo.yaml is the
# shipped default (every PPO setting spelled out, the paper scenario built in).
algo: ppo
seed: 0
output_dir: runs/ppo_v2
obs_version: 2
link_mode: proxy                  # training env (fast); the policy is then evaluated in the same mode
ppo: {learning_rate: 3.0e-4, n_steps: 256, batch_size: 256, n_epochs: 10, net_arch: [64, 64], log_std_init: 0.0}
rl: {total_timesteps: 200000, n_envs: 4, normalize_reward: true, scenarios: [paper.yaml], checkpoint_every: 20000}
eval: {seeds: [0, 1, 2], scenarios: []}
