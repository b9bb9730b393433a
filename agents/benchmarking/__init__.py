"""The tracking benchmark over the controllers and the trained policies, and its statistics.

* :mod:`~agents.benchmarking.suite` -- benchmark suites (``configs/benchmark/*.yaml``);
* :mod:`~agents.benchmarking.registry` -- the named policies (benchmark line-up, sweep baselines);
* :mod:`~agents.benchmarking.benchmark` -- :func:`run_benchmark` and the metric definitions;
* :mod:`~agents.benchmarking.schema` -- the results' JSON Schema, checked with ``jsonschema``;
* :mod:`~agents.benchmarking.report` -- the results table and the plots;
* :mod:`~agents.benchmarking.statistics` -- rliable's IQM, bootstrap CIs, profiles and curves.

It sits above :mod:`agents.evaluation`, :mod:`agents.controllers` and :mod:`agents.rl`, below
:mod:`agents.distributed` and :mod:`agents.study` (tests/test_import_layers.py).
"""
