"""The shipped configs of vibrobot, one copy of each; installed as the package ``vibrobot_configs``.

This folder holds data only (no code): the wheel maps it to the package ``vibrobot_configs``
(``pyproject.toml``), so :mod:`importlib.resources` finds the files from any working
directory; a source checkout reads it in place (:func:`vibrobot_env.files.configs_root`).

* ``env/`` -- env configs (``default``, ``domain_randomized``, ``one_period``, ...;
  :func:`vibrobot_env.config.load_config`);
* ``ppo/``, ``sac/`` -- rl-baselines3-zoo hyperparameter files (:mod:`agents.rl.hyperparams`);
* ``sweep/`` -- Ray Tune sweeps and the RL study (:mod:`agents.distributed.sweep_spec`);
* ``benchmark/`` -- benchmark suites (:mod:`agents.benchmarking.suite`).

A file is named by its folder and stem, e.g. ``ppo/vibrobot``; ``vibrobot config-path NAME``
prints its path.
"""
