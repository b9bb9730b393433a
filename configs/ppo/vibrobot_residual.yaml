# PPO as a residual on the feedback controller, VibroBot-v1 (rl-baselines3-zoo format;
# `vibrobot train --hyperparams vibrobot_residual`).  The env action is the feedback
# controller's (tuned gains) with the agent's correction added to its phase command:
# phase = clip(feedback_phase + 0.5 * residual, -1, 1), direction = the feedback controller's
# (agents/rl/residual.py).  A zero residual is the feedback controller exactly, so training
# starts from the hand-tuned controller; the small initial action noise (log_std_init -1.5,
# i.e. 0.11 in the phase command) keeps the first rollouts near it.  The observation is
# vibrobot_memory.yaml's (with the error integral, layout version 2).  rl-zoo applies
# `vec_env_wrapper` inside VecNormalize, as `vibrobot train` does.
vibrobot_env/VibroBot-v1:
  n_envs: 16
  n_timesteps: !!float 5e5
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-1.5)"
  vec_env_wrapper:
    - agents.rl.residual.ResidualVecEnv: {scale: 0.5}
  env_kwargs:
    # passed to gym.make unchanged (by rl-zoo and by vibrobot train); as in vibrobot_memory.yaml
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
