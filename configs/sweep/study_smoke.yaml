# A minute-long run of the RL study's machinery (study.yaml): two algorithms x 2 seeds with
# tiny budgets, the quick suite, results kept in results_dir (relative to the working
# directory).  `vibrobot sweep study_smoke`; the tests run it and compute its statistics.
name: study_smoke
results_dir: out/study_smoke_runs
algorithms:
  ppo:
    hyperparams:
      n_envs: 4
      n_timesteps: 1024
      policy: MlpPolicy
      n_steps: 64
      batch_size: 64
      n_epochs: 2
      gamma: 0.95
      normalize: "dict(norm_obs=True, norm_reward=False)"
      policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.Tanh)"
      env_kwargs: {config: domain_randomized}
    seeds: 2
  sac:
    algo: sac
    hyperparams:
      n_envs: 4
      n_timesteps: 512
      policy: MlpPolicy
      learning_starts: 128
      buffer_size: 2000
      batch_size: 64
      gamma: 0.95
      gradient_steps: 1
      normalize: "dict(norm_obs=True, norm_reward=False)"
      policy_kwargs: "dict(net_arch=[16, 16])"
      env_kwargs: {config: domain_randomized}
    seeds: 2
train: {eval_freq: 256, n_eval_episodes: 4, checkpoint_freq: 256, threads: 1}
benchmark: {suite: quick, baselines: [averaged, feedback]}
resources: {cpus_per_trial: 1}
failure: {max_failures: 1}
