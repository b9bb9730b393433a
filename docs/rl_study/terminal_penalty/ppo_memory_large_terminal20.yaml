# Probe (issue 22, collisions): configs/ppo/vibrobot_memory_large.yaml (PPO with memory, 256-256)
# with a terminal penalty of 20 instead of the default 1 (as ppo_memory_terminal20.yaml).
#   vibrobot train --algo ppo --hyperparams docs/rl_study/terminal_penalty/ppo_memory_large_terminal20.yaml \
#     --seed S --timesteps 1e6 --eval-freq 2e4 --eval-episodes 16 --no-progress --no-tensorboard
vibrobot_env/VibroBot-v1:
  n_envs: 16
  n_timesteps: !!float 1.5e6
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU, log_std_init=-1.0)"
  env_kwargs:
    # passed to gym.make unchanged (by rl-zoo and by vibrobot train): the env's `config`, a
    # mapping of overrides, a YAML path or a packaged config name.  This is
    # configs/env/domain_randomized.yaml plus the control-change penalty.
    config:
      domain_randomization:
        eps: [0.042, 0.063]
        alpha: [0.38, 0.45]
        beta: [3.5, 5.3]
        delta: [0.8, 1.2]
      observation_noise: {velocity: 0.01, amplitude: 0.01}
      reward: {control_change_weight: 0.02, terminal_penalty: 20.0}
      observation:
        error_integral: {enabled: true, gain: 0.1, limit: 1.0}
