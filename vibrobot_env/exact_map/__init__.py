"""The exact steady-state map: measured average velocity of the exact ODE versus phi0.

The averaged theory (:mod:`vibrobot_env.averaged`) predicts the steady velocity from the
algebraic equations (25)-(29) of the paper.  This package measures it instead: it integrates
the exact stick-slip equations (6)-(8) from rest until the motion is steady, on a grid of
phase shifts ``phi0`` in ``[0, pi]``, for both detuning signs, and stores the result.  It does
not import the averaged theory; the comparison of the two is in :mod:`vibrobot_env.paper`.

Modules, each importing only the ones above it:

* :mod:`~vibrobot_env.exact_map.identity` -- the grid, :class:`MapSettings`, the map key and the
  cache file name (:func:`resolve_grid`, :func:`grid_sha256`, :func:`map_key`,
  :func:`cache_file_path`);
* :mod:`~vibrobot_env.exact_map.file_format` -- the ``.npz`` file format, version 1;
* :mod:`~vibrobot_env.exact_map.velocity_map` -- :class:`VelocityMap`: interpolation, symmetry
  reduction, the inverse :meth:`VelocityMap.controls_for`, save and load;
* :mod:`~vibrobot_env.exact_map.measurement` -- :func:`compute_velocity_map`: the ODE run to
  steady state at every grid point (the definitions of every stored quantity);
* :mod:`~vibrobot_env.exact_map.cache` -- :func:`exact_velocity_map`: the packaged prototype
  map, the memory and disk caches.
"""

from vibrobot_env.exact_map.cache import (
    DATA_FILE,
    cache_dir,
    clear_memory_cache,
    exact_velocity_map,
)
from vibrobot_env.exact_map.identity import (
    FORMAT_VERSION,
    SIGNS,
    MapSettings,
    cache_file_path,
    default_grid,
    grid_sha256,
    map_key,
    params_as_dict,
    resolve_grid,
)
from vibrobot_env.exact_map.measurement import ALT_STARTS, compute_velocity_map
from vibrobot_env.exact_map.velocity_map import VelocityMap, load_velocity_map, reduce_phase_shift

__all__ = [
    "ALT_STARTS",
    "DATA_FILE",
    "FORMAT_VERSION",
    "SIGNS",
    "MapSettings",
    "VelocityMap",
    "cache_dir",
    "cache_file_path",
    "clear_memory_cache",
    "compute_velocity_map",
    "default_grid",
    "exact_velocity_map",
    "grid_sha256",
    "load_velocity_map",
    "map_key",
    "params_as_dict",
    "reduce_phase_shift",
    "resolve_grid",
]
