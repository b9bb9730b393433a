# Probe (issue 22, session 10): configs/dagger/vibrobot_history.yaml with twice the training
# episodes per iteration (128), i.e. twice the labels (153 600), to see whether the student's
# generalisation gap, not its inputs, limits it.
#   vibrobot train --algo dagger --hyperparams docs/rl_study/probes/dagger_episodes128/vibrobot_history_128.yaml \
#     --seed S --eval-episodes 16 --out runs/dagger_128_seedS
vibrobot_env/VibroBot-v1:
  student: ../../../../configs/ppo/vibrobot_history.yaml
  teacher: oracle
  iterations: 5
  episodes: 128
  beta_decay: 0.5
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
