# DAgger (issue 22, learner (c)): a deployable student distilled from the exact-plant MPC oracle.
#   vibrobot train --algo dagger --hyperparams vibrobot_history --seed 0 --out runs/dagger_history
# The student is the actor of configs/ppo/vibrobot_history.yaml (the error integral and the
# last 4 observations and actions); the teacher labels every state the mixture visits (agents/rl/dagger.py).
# About 6 x 1.5 min of oracle labelling per run on an idle core.
vibrobot_env/VibroBot-v1:
  student: ../ppo/vibrobot_history.yaml
  teacher: oracle
  iterations: 5        # after iteration 0, the teacher's own rollouts
  episodes: 64         # training episodes per iteration
  beta_decay: 0.5      # the teacher's share of the actions in iteration i: 0.5 ** i
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
