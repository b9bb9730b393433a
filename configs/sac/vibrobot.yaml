# SAC hyperparameters for VibroBot-v1, rl-baselines3-zoo format (`vibrobot train --algo sac
# --hyperparams vibrobot`, or rl-zoo's --algo sac -conf this file).  Off-policy, continuous
# actions.  Tuned for wall time on 2 CPU cores: 8 batched env copies, one vector step per
# train call and 2 gradient steps per call, i.e. 0.25 gradient steps per transition (SAC's
# default is 1; on a CPU the gradient steps, not the env, set the wall time), small networks.
# The training env of configs/ppo/vibrobot.yaml (domain randomisation, observation
# noise) with a control-change penalty 5x PPO's (0.1): at PPO's 0.02, SAC learned to toggle
# the detuning sign, which pumps the spring to the envelope (84 collisions of its 3 runs on
# the benchmark suite; docs/rl_study.md).
vibrobot_env/VibroBot-v1:
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  learning_rate: !!float 1e-3
  buffer_size: 200000
  learning_starts: 4000
  batch_size: 256
  gamma: 0.95
  tau: 0.02
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    config:
      domain_randomization:
        eps: [0.042, 0.063]
        alpha: [0.38, 0.45]
        beta: [3.5, 5.3]
        delta: [0.8, 1.2]
      observation_noise: {velocity: 0.01, amplitude: 0.01}
      reward: {control_change_weight: 0.1}
