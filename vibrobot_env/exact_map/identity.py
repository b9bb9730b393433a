"""What identifies an exact map: its phi0 grid, its settings, its key and its file name.

A map is fixed by the plant parameters (eps, alpha, beta, delta of eq. 5), the grid of phase
shifts ``phi0`` in ``[0, pi]``, the steady-state detection settings (:class:`MapSettings`)
and :data:`FORMAT_VERSION`.  :func:`map_key` hashes these four into the map's key; the
key names its cache file (:func:`cache_file_path`) and is stored in the file's ``meta``.
Everything that writes or finds map files (the disk cache, ``vibrobot map``) names them
through these functions, so a folder written by one is a cache for the other.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.params import VibroParams

__all__ = [
    "FORMAT_VERSION",
    "SIGNS",
    "MapSettings",
    "cache_file_path",
    "default_grid",
    "grid_sha256",
    "map_key",
    "params_as_dict",
    "resolve_grid",
]

#: Version of the file format *and* of the computation; part of the key.  Bump it when the
#: exact core or the steady-state detection changes its results.
FORMAT_VERSION = 1
#: Detuning sign of each row of the map arrays.
SIGNS = (1, -1)


@dataclass(frozen=True)
class MapSettings:
    """Steady-state detection settings (:mod:`vibrobot_env.exact_map.measurement`).

    Attributes
    ----------
    chunk_periods: excitation periods per chunk (one ``advance_batch`` call).
    rtol, atol: convergence tolerance ``rtol |v| + atol`` on chunk-mean differences.
    n_agree: number of consecutive agreeing chunk differences required.
    max_periods: horizon; runs not converged by then are flagged ``converged = False``.
    settle_rtol, settle_atol: band around the final velocity defining ``settle_time``.
    check_uniqueness: also run the alternative starts
        (:data:`~vibrobot_env.exact_map.measurement.ALT_STARTS`).
    """

    chunk_periods: int = 5
    rtol: float = 1e-6
    atol: float = 1e-8
    n_agree: int = 4
    max_periods: int = 5000
    settle_rtol: float = 1e-2
    settle_atol: float = 1e-3
    check_uniqueness: bool = True

    def __post_init__(self) -> None:
        for name in ("chunk_periods", "n_agree", "max_periods"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.n_agree < 2:
            raise ValueError(f"n_agree must be >= 2, got {self.n_agree!r}")
        if self.max_periods < (self.n_agree + 1) * self.chunk_periods:
            raise ValueError(
                f"max_periods = {self.max_periods} is shorter than the {self.n_agree + 1} "
                f"chunks of {self.chunk_periods} periods the convergence test needs"
            )
        for name in ("rtol", "atol", "settle_rtol", "settle_atol"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        if self.rtol == 0.0 and self.atol == 0.0:
            raise ValueError("rtol and atol cannot both be 0")
        object.__setattr__(self, "check_uniqueness", bool(self.check_uniqueness))


# ============================================================================ the grid
def default_grid() -> NDArray[np.float64]:
    """The default phi0 grid, 161 nodes: step pi/360 (0.5 deg) on [0, pi/6], where the exact
    velocity has stick-slip kinks and a local extremum, and pi/120 (1.5 deg) on [pi/6, pi]."""
    return np.unique(
        np.concatenate([np.linspace(0.0, math.pi / 6, 61), np.linspace(math.pi / 6, math.pi, 101)])
    )


def resolve_grid(grid: ArrayLike | None = None, n_phi: int | None = None) -> NDArray[np.float64]:
    """The validated phi0 grid of a map: ``grid`` as given, or ``n_phi`` uniform nodes on
    ``[0, pi]``, or (neither given) :func:`default_grid`.

    A grid must be 1-d, finite, strictly increasing, with at least 3 nodes, its first node 0
    and its last node pi (to 1e-12, then set exactly).  Raises ``ValueError`` otherwise, or
    when both ``grid`` and ``n_phi`` are given.
    """
    if grid is not None and n_phi is not None:
        raise ValueError("give either grid or n_phi, not both")
    if grid is None:
        if n_phi is None:
            return default_grid()
        if isinstance(n_phi, bool) or int(n_phi) != n_phi or n_phi < 3:
            raise ValueError(f"n_phi must be an integer >= 3, got {n_phi!r}")
        return np.linspace(0.0, math.pi, int(n_phi))
    g = np.array(grid, dtype=np.float64)
    if g.ndim != 1 or g.size < 3:
        raise ValueError(f"grid must be a 1-d array of >= 3 phase shifts, got shape {g.shape}")
    if not np.all(np.isfinite(g)):
        raise ValueError("grid must be finite")
    if np.any(np.diff(g) <= 0.0):
        raise ValueError("grid must be strictly increasing")
    if abs(g[0]) > 1e-12 or abs(g[-1] - math.pi) > 1e-12:
        raise ValueError(f"grid must span [0, pi] (first node 0, last node pi), got [{g[0]!r}, {g[-1]!r}]")
    g[0], g[-1] = 0.0, math.pi
    return g


# ============================================================================ identity
def params_as_dict(params: VibroParams) -> dict[str, float]:
    """The plant parameters that identify a map, ``{"eps", "alpha", "beta", "delta"}``, as
    stored in a map file's ``meta["params"]``."""
    return {"eps": params.eps, "alpha": params.alpha, "beta": params.beta, "delta": params.delta}


def grid_sha256(grid: NDArray[np.float64]) -> str:
    """SHA-256 (hex) of a phi0 grid as little-endian float64 bytes: ``meta["grid_sha256"]``."""
    return hashlib.sha256(np.ascontiguousarray(grid, dtype="<f8").tobytes()).hexdigest()


def map_key(params: VibroParams, grid: NDArray[np.float64], settings: MapSettings) -> str:
    """The key of a map: SHA-256 (hex) over :data:`FORMAT_VERSION`, the exact bits of the
    parameters, :func:`grid_sha256` of the (resolved) grid and the settings.

    Two maps with the same key hold the same numbers; it is stored as ``meta["key"]`` and
    names the cache file (:func:`cache_file_path`).
    """
    payload = {
        "format_version": FORMAT_VERSION,
        "params": {k: float(v).hex() for k, v in params_as_dict(params).items()},
        "grid": grid_sha256(grid),
        "settings": asdict(settings),
    }
    blob = json.dumps(payload, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()


def cache_file_path(key: str, directory: str | Path) -> Path:
    """The file of the map with ``key`` in a cache ``directory``:
    ``directory/exact_map/exact_map_v<FORMAT_VERSION>_<first 24 hex digits of key>.npz``."""
    return Path(directory) / "exact_map" / f"exact_map_v{FORMAT_VERSION}_{key[:24]}.npz"
