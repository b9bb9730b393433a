# VibroBot-v0 environment: the defaults of vibrobot_env.config.default_config(0), spelled out.
env:
  version: 0
  plant: {eps: 0.05232, alpha: 0.4410726887791107, beta: 4.410726887791107, delta: 1.0}
  periods_per_step: 5
  phase_slew: 0.1
  max_episode_steps: 200
  target:
    kind: steps
    range: null          # null = reachable range of the exact steady-state map
    range_margin: 0.95
    n_changes: 3
    min_hold: 25
    reversal_probability: 0.5
  reward: {control_change_weight: 0.0}
  observation_noise: {velocity: 0.0, amplitude: 0.0}
  observation:
    # enabled: a 9th observation component error_integral (layout version 2),
    # I_k = clip(I_{k-1} + gain * tracking_error_k, -limit, limit), I = 0 at reset
    error_integral: {enabled: false, gain: 0.1, limit: 1.0}
  domain_randomization: {eps: null, alpha: null, beta: null, delta: null}
