# A plant outside the domain-randomization box (domain_randomized.yaml): for the benchmark's
# out-of-distribution group.  eps, beta and delta are drawn above the box's upper edges and
# alpha below its lower edge (a larger alpha would violate the no-lift-off condition (9)), so
# every episode's plant lies outside the box in all four parameters.  Same observation noise.
env:
  domain_randomization:
    eps: [0.063, 0.072]    # box: [0.042, 0.063]
    alpha: [0.32, 0.38]    # box: [0.38, 0.45]
    beta: [5.3, 6.2]       # box: [3.5, 5.3]
    delta: [1.2, 1.4]      # box: [0.8, 1.2]
  observation_noise: {velocity: 0.01, amplitude: 0.01}
