"""Controllers, PPO training and the tracking benchmark for VibroBot-v0 (see agents/README.md).

Submodules are imported on demand (``agents.policies`` needs only numpy and vibrobot_env;
``agents.ppo`` and ``agents.sb3_vec_env`` import stable-baselines3/torch when used).
"""
