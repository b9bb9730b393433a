# `vibrobot sweep default` (this file): PPO learning rate x training env, 3 seeds each
# (12 trials), every trial benchmarked on the default suite; see agents/distributed/sweep.py for the format.
name: default
hyperparams: ../ppo/vibrobot.yaml     # the zoo file behind agents/pretrained (relative to this file)
env_id: vibrobot_env/VibroBot-v1
n_timesteps: !!float 5e5              # per trial (the pretrained model had 1.5e6)
seeds: [0, 1, 2]
grid:                                 # full product; values replace the file's entries
  learning_rate: [lin_3e-4, lin_1e-3]
env_settings:                         # training env only; the benchmark suite is the same for all
  randomized: {}                      # the hyperparameter file's env: domain randomization + noise
  nominal: {config_file: default}   # configs/env/default.yaml: the nominal prototype
train:
  eval_freq: 100000                   # held-out evaluation every this many timesteps (0: never)
  n_eval_episodes: 16
  checkpoint_freq: 100000             # SB3 checkpoint, reported to Ray Tune (resume point)
  threads: 1                          # torch and numba threads per trial
benchmark:
  suite: default                      # default | quick | a suite YAML relative to this file
  baselines: [averaged, feedback]
resources:
  cpus_per_trial: 1
  max_concurrent: null                # null: as many as the cluster's CPUs allow
failure:
  max_failures: 2                     # Ray Tune FailureConfig: retries of a crashing trial
