# Recurrent PPO for VibroBot-v1 (rl-baselines3-zoo format, the zoo's algorithm `ppo_lstm`,
# sb3-contrib's RecurrentPPO; `vibrobot train --algo ppo_lstm --hyperparams vibrobot`, or
# `python -m rl_zoo3.train --algo ppo_lstm --env vibrobot_env/VibroBot-v1 -conf <this file>
# --gym-packages vibrobot_env`): PPO with memory (configs/ppo/vibrobot_memory.yaml: the same
# env, error-integral observation, normalisation and PPO settings) with a 64-unit LSTM before
# the actor's and the critic's MLPs (one hidden layer of 64 each, as the zoo's tuned
# PendulumNoVel-v1 entry), so that the policy can estimate the episode's hidden plant
# parameters and the spring's phase from what it has seen.  The LSTM state is reset at each
# episode start; the benchmark carries it per episode (SB3Policy.state_size).
vibrobot_env/VibroBot-v1:
  n_envs: 16
  n_timesteps: !!float 1.5e6
  policy: MlpLstmPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(lstm_hidden_size=64, n_lstm_layers=1, enable_critic_lstm=True, net_arch=dict(pi=[64], vf=[64]), activation_fn=nn.Tanh, log_std_init=-1.0)"
  env_kwargs:
    # passed to gym.make unchanged (by rl-zoo and by vibrobot train): the env config of
    # configs/ppo/vibrobot_memory.yaml (domain randomisation, observation noise, the
    # control-change penalty and the error-integral observation)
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
