# DAgger (issue 22, learner (c)): a deployable student distilled from the exact-plant MPC oracle.
#   vibrobot train --algo dagger --hyperparams vibrobot_memory --seed 0 --out runs/dagger
# The student is PPO-with-memory's actor (its network, error-integral observation and
# randomised env); the teacher labels every state the mixture visits (agents/rl/dagger.py).
# About 6 x 1.5 min of oracle labelling per run on an idle core.
vibrobot_env/VibroBot-v1:
  student: ../ppo/vibrobot_memory.yaml
  teacher: oracle
  iterations: 5        # after iteration 0, the teacher's own rollouts
  episodes: 64         # training episodes per iteration
  beta_decay: 0.5      # the teacher's share of the actions in iteration i: 0.5 ** i
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
