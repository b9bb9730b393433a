# A privileged PPO teacher for VibroBot-v1 (issue 22, learner (b); rl-baselines3-zoo format;
# `vibrobot train --hyperparams vibrobot_privileged`): vibrobot_memory.yaml plus the env's
# privileged option, so the policy sees the Dict observation {"observation": the memory
# observation (9 components), "privileged": the 14 privileged components: the episode's true
# plant parameters, the full mechanical state and the nominal exact map's feedforward}
# (vibrobot_env/envs/options.py).  MultiInputPolicy reads both keys (concatenated);
# VecNormalize normalises each key with its own statistics.
#
# NOT DEPLOYABLE: no robot measures the privileged part.  This is what RL reaches with full
# information, the RL counterpart of the MPC oracle (a bound and a teacher, never a robot's
# controller).  Its benchmark rollout builds the suite's env with the option (the model's
# SB3Policy.env_overrides keep it) and feeds the policy the engine rows [observation,
# privileged].
vibrobot_env/VibroBot-v1:
  n_envs: 16
  n_timesteps: !!float 1.5e6
  policy: MultiInputPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-1.0)"
  env_kwargs:
    # vibrobot_memory.yaml's config (configs/env/domain_randomized.yaml plus the
    # control-change penalty and the error integral) plus the privileged option
    config:
      domain_randomization:
        eps: [0.042, 0.063]
        alpha: [0.38, 0.45]
        beta: [3.5, 5.3]
        delta: [0.8, 1.2]
      observation_noise: {velocity: 0.01, amplitude: 0.01}
      reward: {control_change_weight: 0.02}
      observation:
        error_integral: {enabled: true, gain: 0.1, limit: 1.0}
        privileged: {enabled: true}
