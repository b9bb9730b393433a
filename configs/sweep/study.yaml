# The RL study (docs/rl_study.md): PPO, PPO with the error-integral observation (each also
# with a 256-256 network), SAC and PPO as a residual on the feedback controller,
# every seed trained and benchmarked on the default suite through Ray Tune.
#   vibrobot sweep study            # from the repository root; resumable:
#   vibrobot sweep --resume out/sweep/study
# Each finished trial is kept in results_dir (committed): a rerun, on any machine, skips the
# trials found there.  `vibrobot study` computes the statistics from that folder.
# Budgets (2 CPU cores, one trial per core): PPO 1e6 steps (~7 min), SAC 1.5e5 (~8 min);
# PPO residual 3e5 (~2 min), the 256-256 PPO variants 1e6 (~6 min), the privileged and
# asymmetric PPO 1e6 (~8 min); 38 runs, about 2 hours of wall time.
name: study
results_dir: docs/rl_study/runs
algorithms:
  ppo: {hyperparams: ../ppo/vibrobot.yaml, seeds: 5, n_timesteps: !!float 1e6}
  ppo_memory: {hyperparams: ../ppo/vibrobot_memory.yaml, seeds: 5, n_timesteps: !!float 1e6}
  sac: {hyperparams: ../sac/vibrobot.yaml, algo: sac, seeds: 3, n_timesteps: !!float 1.5e5}
  # added in a later session (the trials above are kept in results_dir and skipped)
  ppo_residual: {hyperparams: ../ppo/vibrobot_residual.yaml, seeds: 5, n_timesteps: !!float 3e5}
  # the larger network of the settings screen (ppo_screen.yaml)
  ppo_large: {hyperparams: ../ppo/vibrobot_large.yaml, seeds: 5, n_timesteps: !!float 1e6}
  ppo_memory_large: {hyperparams: ../ppo/vibrobot_memory_large.yaml, seeds: 5, n_timesteps: !!float 1e6}
  # issue 22's learners (a) and (b): the env's privileged option (a Dict observation).  The
  # privileged teacher sees it all and is not deployable; the asymmetric actor reads only the
  # deployable key (its critic the rest).  The DAgger student (c) is not an SB3 algorithm: its
  # five seeds are `vibrobot train --algo dagger` runs (docs/rl_study.md, scripts/dagger_study.py).
  # Not yet in results_dir (session 9): their five seeds each, trained by `vibrobot train`,
  # are in docs/rl_study/privileged/ and docs/rl_study/asymmetric/ (scripts/dagger_study.py).
  ppo_privileged: {hyperparams: ../ppo/vibrobot_privileged.yaml, seeds: 5, n_timesteps: !!float 1e6}
  ppo_asymmetric: {hyperparams: ../ppo/vibrobot_asymmetric.yaml, seeds: 5, n_timesteps: !!float 1e6}
train:
  eval_freq: 20000        # validation episodes (seeds 1_000_000 + i, not the suite's) every 20k steps
  n_eval_episodes: 16
  checkpoint_freq: 50000  # resume point of an interrupted trial
  threads: 1
benchmark: {suite: default, baselines: [averaged, feedback]}
resources: {cpus_per_trial: 1}
failure: {max_failures: 2}
