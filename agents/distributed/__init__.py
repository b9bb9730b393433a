"""Ray code, behind the ``ray`` extra (``pip install -e ".[train,ray]"``).

* :mod:`~agents.distributed.sweep` -- PPO sweeps on Ray Tune (``vibrobot sweep``), with
  :mod:`~agents.distributed.sweep_spec` (the sweep file), :mod:`~agents.distributed.sweep_trial`
  (one trial) and :mod:`~agents.distributed.sweep_summary` (statistics, table, plot);
* :mod:`~agents.distributed.map_grid` -- the exact map over a (Delta, eps) grid as Ray tasks
  (``vibrobot map``).

Ray is imported only inside the functions that run on it: importing these modules (or parsing
a sweep file) does not import Ray.
"""
