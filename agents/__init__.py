"""Controllers, evaluation, PPO and Ray sweeps for VibroBot-v1 (see agents/README.md).

Sub-packages by kind, imported on demand (importing ``agents`` imports nothing else):

* :mod:`agents.controllers` -- the ``predict`` plumbing, baselines, model-based and feedback
  controllers, the gain tuning and the MPCs (on vibrobot_env and agents.evaluation);
* :mod:`agents.evaluation` -- rollouts, metrics, scenarios (the layer below the controllers);
* :mod:`agents.rl` -- PPO (stable-baselines3): hyperparameter files, model files,
  :class:`~agents.rl.SB3Policy`, training, the SB3 adapter (torch is imported when used);
* :mod:`agents.benchmarking` -- the benchmark suites, the policy registry, the results schema,
  table, plots and statistics;
* :mod:`agents.distributed` -- Ray Tune sweeps and the distributed exact map (``ray`` extra);
* :mod:`agents.study` -- the RL study of a sweep's runs (``vibrobot study``).

Imports go one way: vibrobot_env -> evaluation -> controllers -> rl -> benchmarking ->
distributed -> study -> vibrobot_cli (tests/test_import_layers.py).

The runtime configs (zoo files, benchmark suites, sweeps) are in the top-level ``configs/``
(the package ``vibrobot_configs``; :data:`vibrobot_env.files.CONFIGS_PACKAGE`).
"""
