# Probe (issue 22, collisions): configs/sac/vibrobot.yaml with a terminal penalty of 20 instead of
# the default 1 (as ppo_memory_terminal20.yaml).  Everything else is vibrobot.yaml's (SAC).
#   vibrobot train --algo sac --hyperparams docs/rl_study/terminal_penalty/sac_terminal20.yaml \
#     --seed S --timesteps 1.5e5 --eval-freq 2e4 --eval-episodes 16 --no-progress --no-tensorboard
vibrobot_env/VibroBot-v1:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  learning_rate: !!float 1e-3
  buffer_size: 200000
  learning_starts: 4000
  batch_size: 256
  gamma: 0.95
  tau: 0.02
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    config:
      domain_randomization:
        eps: [0.042, 0.063]
        alpha: [0.38, 0.45]
        beta: [3.5, 5.3]
        delta: [0.8, 1.2]
      observation_noise: {velocity: 0.01, amplitude: 0.01}
      reward: {control_change_weight: 0.1, terminal_penalty: 20.0}
