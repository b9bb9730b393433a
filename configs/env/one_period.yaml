# One excitation period per control interval (used by the speed benchmark).
env:
  periods_per_step: 1
  max_episode_steps: 1000
