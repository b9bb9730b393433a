# `vibrobot benchmark --quick`: 6 episodes per group, all step schedules drawn at random
# (agents.benchmarking.suite.default_suite(quick=True)).  The project's targets refer to the default suite.
# Episode j of a group is reset with seed = seed_base + seed_offset + j (held out: PPO training,
# its eval callback and the feedback tuning use other seeds, see agents/evaluation/scenarios.py).
name: quick
range_fraction: 0.9        # targets within 0.9 * [v_min, v_max] of the nominal exact map
settle_band: 0.05          # |v - target| / v_top band of the settling time
steady_window: 10          # final steps of a segment used for the steady-state error
phase_change_tol: 0.05     # rad; smaller phase-command changes are not counted as control changes
seed_base: 9000000
groups:
  - name: constant
    kind: constant
    n_episodes: 6
    steps: 100
    seed_offset: 0
    description: constant targets across the reachable range, nominal plant
  - name: steps
    kind: steps
    n_episodes: 6
    steps: 200
    n_changes: 3
    fixed: false
    seed_offset: 1000
    description: 3 step changes incl. reversals, nominal plant
  - name: constant_dr
    kind: constant
    n_episodes: 6
    steps: 100
    seed_offset: 2000
    env_config: domain_randomized   # shipped in configs/env/ (or a path relative to this file)
    description: constant targets, domain-randomized plant (held-out seeds)
  - name: steps_dr
    kind: steps
    n_episodes: 6
    steps: 200
    n_changes: 3
    fixed: false
    seed_offset: 3000
    env_config: domain_randomized   # shipped in configs/env/ (or a path relative to this file)
    description: step changes, domain-randomized plant (held-out seeds)
  - name: ramps
    kind: ramp
    n_episodes: 6
    steps: 200
    seed_offset: 4000
    description: ramps at three rates (hold 30 steps, ramp over 20, 50 or 100 steps, hold), nominal plant
  - name: sines
    kind: sine
    n_episodes: 6
    steps: 200
    seed_offset: 5000
    description: sinusoidal targets at three rates (periods of 40, 80 and 160 steps), nominal plant
  - name: steps_ood
    kind: steps
    n_episodes: 6
    steps: 200
    n_changes: 3
    fixed: false
    seed_offset: 6000
    env_config: out_of_distribution   # a plant outside the randomization box (configs/env/)
    description: step changes, plant outside the randomization box (held-out seeds)
