"""Controllers, evaluation, PPO and Ray sweeps for VibroBot-v1 (see agents/README.md).

Sub-packages by kind, imported on demand (importing ``agents`` imports nothing else):

* :mod:`agents.controllers` -- the ``predict`` plumbing, baselines, model-based and feedback
  controllers, the gain tuning (numpy and vibrobot_env only);
* :mod:`agents.evaluation` -- rollouts, metrics, scenarios, the benchmark suite, the policy
  registry, the results schema, table and plots;
* :mod:`agents.rl` -- PPO (stable-baselines3): hyperparameter files, model files,
  :class:`~agents.rl.PPOPolicy`, training, the SB3 adapter (torch is imported when used);
* :mod:`agents.distributed` -- Ray Tune sweeps and the distributed exact map (``ray`` extra).

Runtime configs ship in ``configs/`` (ppo, benchmark, sweep).  The former flat modules
(``agents.policies``, ``agents.ppo``, ``agents.benchmark``, ``agents.scenarios``,
``agents.sweep``, ``agents.tuning``) re-export their names from the new places.
"""
