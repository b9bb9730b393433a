# DAgger against an ensemble (issue 22): one network distilled from the packaged ensemble of
# four DAgger students (agents/pretrained/dagger_ensemble, the `switched_ensemble` row's policy).
#   vibrobot train --algo dagger --hyperparams vibrobot_history_distil --seed 0 --out runs/distil
# The student is the actor of configs/ppo/vibrobot_history.yaml, as each member's.  The teacher
# reads the student's observation (history included) and labels a state with one forward pass
# of its four members, where the oracle searches candidate futures: labels are cheap, so an
# iteration runs 4x the episodes of vibrobot_history.yaml.  Deployable end to end: the
# teacher is itself a deployable policy.
vibrobot_env/VibroBot-v1:
  student: ../ppo/vibrobot_history.yaml
  teacher: dagger_ensemble
  iterations: 5        # after iteration 0, the teacher's own rollouts
  episodes: 256        # training episodes per iteration
  beta_decay: 0.5      # the teacher's share of the actions in iteration i: 0.5 ** i
  epochs: 30
  batch_size: 256
  learning_rate: 0.001
