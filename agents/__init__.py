"""Controllers, evaluation, PPO and Ray sweeps for VibroBot-v1 (see agents/README.md).

Sub-packages by kind, imported on demand (importing ``agents`` imports nothing else):

* :mod:`agents.controllers` -- the ``predict`` plumbing, baselines, model-based and feedback
  controllers, the gain tuning (numpy and vibrobot_env only);
* :mod:`agents.evaluation` -- rollouts, metrics, scenarios, the benchmark suite, the policy
  registry, the results schema, table and plots;
* :mod:`agents.rl` -- PPO (stable-baselines3): hyperparameter files, model files,
  :class:`~agents.rl.SB3Policy`, training, the SB3 adapter (torch is imported when used);
* :mod:`agents.distributed` -- Ray Tune sweeps and the distributed exact map (``ray`` extra).

The runtime configs (zoo files, benchmark suites, sweeps) are in the top-level ``configs/``
(the package ``vibrobot_configs``; :data:`vibrobot_env.files.CONFIGS_PACKAGE`).
"""
