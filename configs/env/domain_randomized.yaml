# A plant that differs from the model: eps, alpha, beta and delta drawn per episode.
# alpha is capped so that the no-lift-off condition (9) holds at every rotor speed.
env:
  domain_randomization:
    eps: [0.042, 0.063]
    alpha: [0.38, 0.45]
    beta: [3.5, 5.3]
    delta: [0.8, 1.2]
  observation_noise: {velocity: 0.01, amplitude: 0.01}
