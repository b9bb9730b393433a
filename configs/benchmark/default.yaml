# The RL study's tracking suite (agents.benchmarking.suite.default_suite(); the sweeps' `suite: default`):
# the first four groups of full.yaml (the suite `vibrobot benchmark` runs).  Kept as it is, so
# that the study's committed runs stay comparable with new ones.
# Episode j of a group is reset with seed = seed_base + seed_offset + j (held out: PPO training,
# its eval callback and the feedback tuning use other seeds, see agents/evaluation/scenarios.py).
name: default
range_fraction: 0.9        # targets within 0.9 * [v_min, v_max] of the nominal exact map
settle_band: 0.05          # |v - target| / v_top band of the settling time
steady_window: 10          # final steps of a segment used for the steady-state error
phase_change_tol: 0.05     # rad; smaller phase-command changes are not counted as control changes
seed_base: 9000000
groups:
  - name: constant
    kind: constant
    n_episodes: 24
    steps: 100
    seed_offset: 0
    description: constant targets across the reachable range, nominal plant
  - name: steps
    kind: steps
    n_episodes: 48
    steps: 200
    n_changes: 3
    fixed: true
    seed_offset: 1000
    description: 3 step changes incl. reversals, nominal plant
  - name: constant_dr
    kind: constant
    n_episodes: 24
    steps: 100
    seed_offset: 2000
    env_config: domain_randomized   # shipped in configs/env/ (or a path relative to this file)
    description: constant targets, domain-randomized plant (held-out seeds)
  - name: steps_dr
    kind: steps
    n_episodes: 48
    steps: 200
    n_changes: 3
    fixed: true
    seed_offset: 3000
    env_config: domain_randomized   # shipped in configs/env/ (or a path relative to this file)
    description: step changes, domain-randomized plant (held-out seeds)
