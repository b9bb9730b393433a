# Probe (issue 22, item 4): PPO with memory on the nominal plant (no randomisation, no noise),
# velocity commands (action.mode velocity) and a low initial exploration noise (log_std -2.5
# against -1.0).  Seed 0, 1 M steps:
#   vibrobot train --algo ppo --hyperparams docs/rl_study/probes/ppo_velocity_nominal.yaml --seed 0 \
#     --no-progress --no-tensorboard --eval-episodes 16 --out runs/velocity_nominal
# docs/rl_study/probes/velocity_nominal/ holds its selected model and logs.
vibrobot_env/VibroBot-v1:
  n_envs: 16
  n_timesteps: !!float 1e6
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
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-2.5)"
  env_kwargs:
    config:
      reward: {control_change_weight: 0.02}
      action: {mode: velocity}
      observation:
        error_integral: {enabled: true, gain: 0.1, limit: 1.0}
