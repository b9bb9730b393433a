# PPO with memory, an observation history and the target age for VibroBot-v1
# (rl-baselines3-zoo format; `vibrobot train --hyperparams vibrobot_history_age`):
# vibrobot_history.yaml plus the env's target age (issue 22: how many intervals the shown
# target has stayed the same, capped at 32; computed in the compiled step,
# vibrobot_env/envs/options.py).  Also the student of configs/dagger/vibrobot_history_age.yaml.
vibrobot_env/VibroBot-v1:
  n_envs: 16
  n_timesteps: !!float 1.5e6
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-1.0)"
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
      reward: {control_change_weight: 0.02}
      observation:
        error_integral: {enabled: true, gain: 0.1, limit: 1.0}
        history: {enabled: true, length: 4}
        target_age: {enabled: true, limit: 32}
