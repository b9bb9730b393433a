# VibroBot-v1 environment: the defaults of vibrobot_env.config.default_config(), spelled out.
env:
  version: 1
  plant: {eps: 0.05232, alpha: 0.4410726887791107, beta: 4.410726887791107, delta: 1.0}
  envelope:               # units of the rotor arm l = 0.03 m: 0.75 m each (docs/physical_envelope.md)
    rest_length: 25.0     # the bodies collide when x2 - x1 reaches -rest_length
    max_stretch: 25.0     # the spring leaves its linear range when x2 - x1 reaches +max_stretch
  periods_per_step: 5
  phase_slew: 0.1
  max_episode_steps: 200  # vector env, SB3 adapter, engine; the single env: gym.make's TimeLimit
  target:
    kind: steps
    range: null          # null = reachable range of the exact steady-state map
    range_margin: 0.95
    min_hold: 25         # each hold lasts a uniform whole number of steps in [min_hold, max_hold]
    max_hold: 75
    reversal_probability: 0.5
  reward: {control_change_weight: 0.0, terminal_penalty: 1.0}
  observation_noise: {velocity: 0.0, amplitude: 0.0}
  observation:
    # enabled: a 9th observation component error_integral (layout version 2),
    # I_k = clip(I_{k-1} + gain * tracking_error_k, -limit, limit), I = 0 at reset
    error_integral: {enabled: false, gain: 0.1, limit: 1.0}
  domain_randomization: {eps: null, alpha: null, beta: null, delta: null}
