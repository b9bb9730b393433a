# A privileged PPO teacher that commands velocities (issue 22, learner (b) with item 4's lever;
# `vibrobot train --hyperparams docs/rl_study/probes/privileged_levers/ppo_privileged_velocity.yaml`): vibrobot_privileged.yaml plus the
# env's velocity action (`action: {mode: velocity}`): the policy asks for a steady velocity and
# the nominal plant's exact map turns it into phi0 and the detuning sign
# (vibrobot_env/envs/options.py), the way operational-space control hands a learner the model's
# inverse.  Everything else is vibrobot_privileged.yaml's.
#
# NOT DEPLOYABLE: no robot measures the privileged part (see vibrobot_privileged.yaml).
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
    # vibrobot_privileged.yaml's config plus the velocity action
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
      action: {mode: velocity}
