# DAgger (issue 22, learner (c)) with the target age: configs/dagger/vibrobot_history.yaml with
# the student of configs/ppo/vibrobot_history_age.yaml (the error integral, the last 4
# observations and actions, and how many intervals the target has stayed the same).
#   vibrobot train --algo dagger --hyperparams vibrobot_history_age --seed 0 --out runs/dagger_age
# The oracle fixes a boost or brake plan when the target jumps, so its action depends on the time
# since the jump (docs/rl_study.md, "Levers tried in session 10").
vibrobot_env/VibroBot-v1:
  student: ../ppo/vibrobot_history_age.yaml
  teacher: oracle
  iterations: 5        # after iteration 0, the teacher's own rollouts
  episodes: 64         # training episodes per iteration
  beta_decay: 0.5      # the teacher's share of the actions in iteration i: 0.5 ** i
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
