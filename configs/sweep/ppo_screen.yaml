# A single-seed screen of PPO-with-memory settings (docs/rl_study.md, "PPO settings"):
# network x reward normalisation x gamma, 500 k steps each, the study's validation episodes.
#   vibrobot sweep ppo_screen    # ~25 min on 2 cores
name: ppo_screen
hyperparams: ../ppo/vibrobot_memory.yaml   # relative to this file
env_id: vibrobot_env/VibroBot-v1
n_timesteps: !!float 5e5
seeds: [0]
grid:
  policy_kwargs:
    - "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-1.0)"
    - "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU, log_std_init=-1.0)"
  normalize:
    - "dict(norm_obs=True, norm_reward=False)"
    - "dict(norm_obs=True, norm_reward=True)"
  gamma: [0.95, 0.99]
train:
  eval_freq: 20000
  n_eval_episodes: 16
  checkpoint_freq: 100000
  threads: 1
benchmark:
  suite: quick
  baselines: [feedback]
resources:
  cpus_per_trial: 1
failure:
  max_failures: 1
