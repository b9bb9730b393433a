# Probe (issue 22): DAgger as configs/dagger/vibrobot_history.yaml with the last 12 observations
# and actions instead of 4 (ppo_history12.yaml).  Seed 0 ran as
#   vibrobot train --algo dagger --hyperparams docs/rl_study/probes/dagger_history12.yaml --seed 0 \
#     --eval-episodes 16 --out docs/rl_study/probes/dagger_history12
# (from a copy of the file in another folder: the run records that path).
vibrobot_env/VibroBot-v1:
  student: ppo_history12.yaml
  teacher: oracle
  iterations: 5        # after iteration 0, the teacher's own rollouts
  episodes: 64         # training episodes per iteration
  beta_decay: 0.5      # the teacher's share of the actions in iteration i: 0.5 ** i
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
