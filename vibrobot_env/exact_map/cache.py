"""Where maps come from: :func:`exact_velocity_map`, the packaged prototype map and the caches.

* The prototype map (default grid and settings) ships with the package as
  ``vibrobot_env/data/exact_map_prototype_v1.npz`` (:data:`DATA_FILE`; regenerate it with
  ``scripts/make_exact_map.py``).
* Any other map is measured on demand (:func:`~vibrobot_env.exact_map.compute_velocity_map`)
  and cached in memory and on disk, in :func:`cache_dir`, under the file name of
  :func:`~vibrobot_env.exact_map.identity.cache_file_path` (its key covers the parameters,
  the grid, the settings and the format version).
* A cache file that cannot be read or does not match its key is recomputed and overwritten
  (with a warning), never fatal.
"""

from __future__ import annotations

import os
import warnings
from importlib import resources
from pathlib import Path

from numpy.typing import ArrayLike

from vibrobot_env.exact_map.identity import (
    FORMAT_VERSION,
    MapSettings,
    cache_file_path,
    default_grid,
    map_key,
    resolve_grid,
)
from vibrobot_env.exact_map.measurement import compute_velocity_map
from vibrobot_env.exact_map.velocity_map import VelocityMap, load_velocity_map
from vibrobot_env.params import VibroParams

__all__ = ["DATA_FILE", "cache_dir", "clear_memory_cache", "exact_velocity_map"]

#: The packaged prototype map, in ``vibrobot_env/data``.
DATA_FILE = f"exact_map_prototype_v{FORMAT_VERSION}.npz"

_MEMORY: dict[str, VelocityMap] = {}


def cache_dir() -> Path:
    """Disk cache directory: ``$VIBROBOT_CACHE_DIR``, else ``$XDG_CACHE_HOME/vibrobot``, else
    ``~/.cache/vibrobot``."""
    explicit = os.environ.get("VIBROBOT_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "vibrobot"


def clear_memory_cache() -> None:
    """Forget the maps held in memory (disk cache files are kept)."""
    _MEMORY.clear()


def _load_packaged(key: str) -> VelocityMap | None:
    """The packaged prototype map if it is readable and has ``key``; else None (warned)."""
    try:
        ref = resources.files("vibrobot_env").joinpath("data", DATA_FILE)
        with ref.open("rb") as fh:
            vmap = load_velocity_map(fh)
    except (OSError, ValueError) as exc:
        warnings.warn(
            f"packaged exact map {DATA_FILE} unusable ({exc}); recomputing", RuntimeWarning, stacklevel=3
        )
        return None
    if vmap.meta.get("key") != key:
        warnings.warn(
            f"packaged exact map {DATA_FILE} does not match the current settings; "
            "recomputing (regenerate it with scripts/make_exact_map.py)",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    return vmap


def _load_cached(path: Path, key: str) -> VelocityMap | None:
    """The map in the cache file ``path`` if it exists, is readable and has ``key``."""
    if not path.exists():
        return None
    try:
        vmap = load_velocity_map(path)
        if vmap.meta.get("key") != key:
            raise ValueError("cache key mismatch")
    except ValueError as exc:
        warnings.warn(
            f"exact map cache file {path} unusable ({exc}); recomputing", RuntimeWarning, stacklevel=3
        )
        return None
    return vmap


def exact_velocity_map(
    params: VibroParams | None = None,
    *,
    grid: ArrayLike | None = None,
    n_phi: int | None = None,
    settings: MapSettings | None = None,
    cache: bool = True,
    cache_directory: str | os.PathLike[str] | None = None,
) -> VelocityMap:
    """The exact steady-state map for ``params`` (default: the prototype).

    The prototype with the default grid and settings is read from the packaged file.  Other
    maps are computed with :func:`~vibrobot_env.exact_map.compute_velocity_map` and cached in
    memory and on disk (:func:`cache_dir`, or ``cache_directory``); ``cache=False`` bypasses
    both caches (and the packaged file).  A damaged or mismatching cache file is recomputed and
    overwritten.  ``grid``/``n_phi``/``settings`` as in ``compute_velocity_map``.
    """
    params = VibroParams.prototype() if params is None else params
    settings = MapSettings() if settings is None else settings
    g = resolve_grid(grid, n_phi)
    key = map_key(params, g, settings)
    if not cache:
        return compute_velocity_map(params, grid=g, settings=settings)
    if key in _MEMORY:
        return _MEMORY[key]
    vmap = None
    if key == map_key(VibroParams.prototype(), default_grid(), MapSettings()):
        vmap = _load_packaged(key)
    path = cache_file_path(key, cache_dir() if cache_directory is None else cache_directory)
    if vmap is None:
        vmap = _load_cached(path, key)
    if vmap is None:
        vmap = compute_velocity_map(params, grid=g, settings=settings)
        try:
            vmap.save(path)
        except OSError as exc:
            warnings.warn(f"could not write exact map cache {path}: {exc}", RuntimeWarning, stacklevel=2)
    _MEMORY[key] = vmap
    return vmap
