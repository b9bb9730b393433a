# Like vibrobot.yaml but without the control-change penalty: the reward is the tracking error
# alone.  PPO then learns to toggle the detuning sign about every other step (the average rotor
# speed is then ~sqrt(2), i.e. the spring mode is driven at resonance) -- it still tracks, but
# with ~100 sign flips per 200-step episode (see agents/README.md, "PPO").
vibrobot_env/VibroBot-v1:
  n_envs: 16
  n_timesteps: !!float 1.5e6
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
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-1.0)"
  env_kwargs:
    # passed to gym.make unchanged (by rl-zoo and by vibrobot train): the env's `config`, a
    # mapping of overrides, a YAML path or the name of a config in configs/env/
    config: domain_randomized
