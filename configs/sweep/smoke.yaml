# A minute-long check of the sweep machinery: 2 seeds x 2 learning rates, tiny PPO budget,
# quick benchmark suite.  `vibrobot sweep smoke` (this file)
name: smoke
hyperparams:                          # an inline zoo entry (instead of a file path)
  n_envs: 4
  n_timesteps: 2048
  policy: MlpPolicy
  n_steps: 64
  batch_size: 64
  n_epochs: 2
  gamma: 0.95
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=[32, 32], activation_fn=nn.Tanh)"
  env_kwargs:
    config: domain_randomized   # the env's config: a packaged config name, a path or a mapping
seeds: 2
grid:
  learning_rate: [lin_3e-4, lin_1e-3]
train: {eval_freq: 0, checkpoint_freq: 1024, threads: 1}
benchmark: {suite: quick, baselines: [averaged, feedback]}
resources: {cpus_per_trial: 1}
failure: {max_failures: 1}
