# Asymmetric PPO for VibroBot-v1 (issue 22, learner (a); Pinto et al. 2017; rl-baselines3-zoo
# format; `vibrobot train --hyperparams vibrobot_asymmetric`): vibrobot_memory.yaml with the
# env's privileged option, and a policy whose critic reads the whole Dict observation
# ({"observation": the memory observation, "privileged": the 14 privileged components}) and
# whose actor reads the "observation" key only (agents/rl/asymmetric.py; its features
# extractors are not shared).
#
# Deployable: the privileged part reaches the value estimate, never the action.  The saved
# actor (exported, input key "observation") runs on the default memory observation; the
# benchmark builds the suite's env without the privileged option (SB3Policy.env_overrides).
vibrobot_env/VibroBot-v1:
  n_envs: 16
  n_timesteps: !!float 1.5e6
  policy: agents.rl.asymmetric.AsymmetricActorCriticPolicy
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
    # vibrobot_memory.yaml's config plus the privileged option (for the critic)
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
