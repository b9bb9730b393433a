"""The exact steady-state map: measured average velocity of the exact ODE versus phi0.

The averaged theory (:mod:`vibrobot_env.averaged`) predicts the steady velocity from the
algebraic equations (25)-(29) of the paper.  This module measures it instead: it integrates
the exact stick-slip equations (6)-(8) with the closed-form core
(:func:`vibrobot_env.dynamics.advance_batch`) from rest until the motion is steady, on a grid
of phase shifts ``phi0`` in ``[0, pi]`` and for both detuning signs, and stores the result.

Definition of the map
---------------------
For a phase shift ``phi0`` and a detuning sign ``s`` both rotors turn at
``nu = params.rotor_speed(s)`` with ``phi2 - phi1 = phi0``.  The system starts at rest at the
origin with ``phi1 = 0``, ``phi2 = phi0`` (:func:`~vibrobot_env.dynamics.rest_state`, the
paper's zero initial conditions) and is advanced in *chunks* of ``chunk_periods`` whole
excitation periods ``2 pi / nu``.  The chunk mean velocity ``m_k = (X(t_k) - X(t_{k-1})) /
(t_k - t_{k-1})`` of the midpoint ``X = (x1 + x2)/2`` is recorded after each chunk.

* **Converged** when the last ``n_agree`` consecutive differences ``|m_k - m_{k-1}|`` are all
  ``<= tol = rtol |m_k| + atol`` *and* the geometric extrapolation of the remaining error,
  ``|m_k - m_{k-1}| rho / (1 - rho)`` with ``rho`` the largest ratio of successive differences
  in that window (capped at 0.9), is ``<= tol`` too.  The second test stops a slow exponential
  approach (tiny differences per chunk, but a large distance to the limit) from passing.
* A run's results are taken (frozen) at the chunk where it first passes; it keeps advancing
  with the batch but nothing later is used.  A run that never passes is flagged
  ``converged = False`` and gets the values of the last chunk of the horizon.
* **velocity** is that chunk's mean, **amplitude** the amplitude of the half deflection
  ``y = (x2 - x1)/2`` at that chunk's end, ``sqrt(y^2 + (y'/nu)^2)``
  (:attr:`~vibrobot_env.dynamics.StepResult.amplitude`; the variable ``a`` of eq. 12).  Since
  every run lasts whole periods, it is sampled at rotor phase ``phi1 = 0`` (mod 2 pi).
  Defaults: chunks of 5 periods, ``rtol = 1e-6``, ``atol = 1e-8``, ``n_agree = 4``, horizon
  5000 periods (:class:`MapSettings`); the prototype needs at most ~1850 time units.
* **residual** is the final tolerance achieved: the larger of the last ``n_agree`` chunk
  differences and the extrapolated error; **tolerance** the ``tol`` it was compared with.
* **settle_time** (dimensionless time) is the end of the last chunk whose mean is *outside*
  the band ``settle_rtol |v| + settle_atol`` (default 1 % + 1e-3) around the final velocity
  (0 if the first chunk is already inside; resolution one chunk).  **converge_time** is the
  end of the chunk at which the convergence test first passed (NaN if never).
* **Uniqueness.**  Three further starts are run alongside (:data:`ALT_STARTS`): rest with both
  rotor phases advanced by pi, and moving fast forwards / backwards with a stretched /
  compressed spring.  **unique** is True where all of them converge to the rest start's
  velocity within ``10 tol``; their velocities are kept in ``velocity_alt``.  This detects
  coexisting attractors reachable from very different states; it cannot prove uniqueness.

All grid points, both signs and all starts advance together, one ``advance_batch`` call per
chunk, until every run has converged or ``max_periods`` is reached.

Interpolation and symmetry
--------------------------
:meth:`VelocityMap.velocity` and :meth:`VelocityMap.amplitude` interpolate the grid with a
monotone piecewise-cubic Hermite interpolant (PCHIP): exact at the nodes, monotone wherever the
node values are, never overshooting them (so the extreme velocities are node values).  With the
default grid (:func:`default_grid`) the interpolation error is below 2e-4 everywhere and below
3e-5 for phi0 > 0.6 (measured against a 2881-point map).  Phase shifts outside ``[0, pi]`` are
reduced by the exact symmetries of eqs. (6)-(8): ``2 pi``-periodicity, and
``phi0 -> 2 pi - phi0`` (i.e. ``-phi0``), which is the same robot with the bodies relabelled and
time shifted by ``phi0 / nu`` -- the same steady velocity whenever the steady motion is unique
(checked, see above).

The inverse :meth:`VelocityMap.controls_for` is described there.

Storage and caching
-------------------
The prototype map (default grid and settings) ships with the package as
``vibrobot_env/data/exact_map_prototype_v1.npz`` (regenerate with
``scripts/make_exact_map.py``).  Any other map is computed on demand by
:func:`exact_velocity_map` and cached in memory and on disk, in ``$VIBROBOT_CACHE_DIR`` or else
``$XDG_CACHE_HOME/vibrobot`` or else ``~/.cache/vibrobot``, file
``exact_map/exact_map_v<FORMAT_VERSION>_<hash>.npz`` where the hash covers the parameters, the
grid, the settings and :data:`FORMAT_VERSION`.  A cache file that cannot be read or does not
match is recomputed and overwritten (with a warning), never fatal.  Bump
:data:`FORMAT_VERSION` when the core or the steady-state detection changes its results.

File format (version 1)
-----------------------
An ``.npz`` (no pickles) with arrays, rows ordered as :data:`SIGNS` = (+1, -1)::

    phi0           (n,)         grid of phase shifts, increasing, from 0 to pi
    signs          (2,)         detuning sign of each row: [+1, -1]
    velocity       (2, n)       steady average velocity from rest
    amplitude      (2, n)       steady spring amplitude (half deflection)
    settle_time    (2, n)       1 % settling time from rest [dimensionless time]
    converge_time  (2, n)       time at which the convergence test passed (NaN: never)
    converged      (2, n) bool
    residual       (2, n)       final tolerance achieved
    tolerance      (2, n)       rtol |v| + atol
    unique         (2, n) bool  all alternative starts agree
    velocity_alt   (2, A, n)    steady velocity from each alternative start
    converged_alt  (2, A, n) bool
    stuck_fraction (2, n, 2)    fraction of the last chunk each body spent stuck
    switches_per_period (2, n)  stick/slip switches per excitation period, last chunk
    meta           ()           JSON string: format_version, params, settings, grid hash,
                                cache key, code_version, created, compute_seconds, alt_starts
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.averaged import Controls
from vibrobot_env.dynamics import STATE_SIZE, advance_batch, make_state, rest_state
from vibrobot_env.params import VibroParams, check_detuning_sign

__all__ = [
    "ALT_STARTS",
    "DATA_FILE",
    "FORMAT_VERSION",
    "SIGNS",
    "MapSettings",
    "VelocityMap",
    "cache_dir",
    "clear_memory_cache",
    "compare_with_averaged",
    "comparison_markdown",
    "compute_velocity_map",
    "default_grid",
    "exact_velocity_map",
    "load_velocity_map",
    "plot_exact_vs_averaged",
    "reduce_phase_shift",
]

#: Version of the file format *and* of the computation; part of the cache key.
FORMAT_VERSION = 1
#: The packaged prototype map, in ``vibrobot_env/data``.
DATA_FILE = f"exact_map_prototype_v{FORMAT_VERSION}.npz"
#: Detuning sign of each row of the map arrays.
SIGNS = (1, -1)

TWO_PI = 2.0 * math.pi

#: Alternative initial states for the uniqueness check: (name, keyword arguments of
#: :func:`~vibrobot_env.dynamics.make_state` added to ``phi1 = 0, phi2 = phi0``).
ALT_STARTS: tuple[tuple[str, dict[str, float]], ...] = (
    ("rest, rotor phases advanced by pi", {"phase": math.pi}),
    ("moving forwards at v = +3, spring stretched y = +2", {"x1": -2.0, "x2": 2.0, "v": 3.0}),
    ("moving backwards at v = -3, spring compressed y = -2", {"x1": 2.0, "x2": -2.0, "v": -3.0}),
)

_REQUIRED = (
    "phi0", "signs", "velocity", "amplitude", "settle_time", "converge_time", "converged",
    "residual", "tolerance", "unique", "velocity_alt", "converged_alt", "stuck_fraction",
    "switches_per_period", "meta",
)


@dataclass(frozen=True)
class MapSettings:
    """Steady-state detection settings (see the module docstring).

    Attributes
    ----------
    chunk_periods: excitation periods per chunk (one ``advance_batch`` call).
    rtol, atol: convergence tolerance ``rtol |v| + atol`` on chunk-mean differences.
    n_agree: number of consecutive agreeing chunk differences required.
    max_periods: horizon; runs not converged by then are flagged ``converged = False``.
    settle_rtol, settle_atol: band around the final velocity defining ``settle_time``.
    check_uniqueness: also run the :data:`ALT_STARTS`.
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


# ============================================================================ phase handling
def reduce_phase_shift(phi0: ArrayLike) -> NDArray[np.float64]:
    """Map any finite phase shift to ``[0, pi]``: ``2 pi``-periodicity, then
    ``phi0 -> 2 pi - phi0`` (the bodies relabelled; see the module docstring).

    Raises ``ValueError`` (naming the value) for NaN or infinite input.
    """
    phi = np.asarray(phi0, dtype=np.float64)
    if not np.all(np.isfinite(phi)):
        bad = phi[~np.isfinite(phi)].flat[0]
        raise ValueError(f"phi0 must be finite (radians), got {bad!r}")
    r = np.mod(phi, TWO_PI)
    r = np.where(r > math.pi, TWO_PI - r, r)
    return np.clip(r, 0.0, math.pi)


def _check_signs(detuning_sign: ArrayLike) -> NDArray[np.int64]:
    s = np.asarray(detuning_sign)
    if s.ndim == 0:
        return np.asarray(check_detuning_sign(s.item()), dtype=np.int64)
    try:
        f = s.astype(np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"detuning_sign must be +1 or -1, got {detuning_sign!r}") from None
    bad = (f != 1.0) & (f != -1.0)
    if bad.any():
        raise ValueError(f"detuning_sign must be +1 or -1, got {s[bad].flat[0]!r}")
    return f.astype(np.int64)


def default_grid() -> NDArray[np.float64]:
    """The default phi0 grid, 161 nodes: step pi/360 (0.5 deg) on [0, pi/6], where the exact
    velocity has stick-slip kinks and a local extremum, and pi/120 (1.5 deg) on [pi/6, pi]."""
    return np.unique(
        np.concatenate([np.linspace(0.0, math.pi / 6, 61), np.linspace(math.pi / 6, math.pi, 101)])
    )


def _check_grid(grid: ArrayLike | None, n_phi: int | None) -> NDArray[np.float64]:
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
        raise ValueError(
            f"grid must span [0, pi] (first node 0, last node pi), got [{g[0]!r}, {g[-1]!r}]"
        )
    g[0], g[-1] = 0.0, math.pi
    return g


# ============================================================================ computation
def _params_dict(params: VibroParams) -> dict[str, float]:
    return {"eps": params.eps, "alpha": params.alpha, "beta": params.beta, "delta": params.delta}


def _grid_hash(grid: NDArray[np.float64]) -> str:
    return hashlib.sha256(np.ascontiguousarray(grid, dtype="<f8").tobytes()).hexdigest()


def _map_key(params: VibroParams, grid: NDArray[np.float64], settings: MapSettings) -> str:
    payload = {
        "format_version": FORMAT_VERSION,
        "params": {k: float(v).hex() for k, v in _params_dict(params).items()},
        "grid": _grid_hash(grid),
        "settings": asdict(settings),
    }
    blob = json.dumps(payload, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()


def _code_version() -> str:
    try:
        from importlib.metadata import version

        return version("vibrobot")
    except Exception:
        return "unknown"


def _initial_states(params: VibroParams, grid: NDArray[np.float64], sign: int,
                    alt: bool) -> NDArray[np.float64]:
    """States (A, n, 8): the rest start, then the ALT_STARTS if ``alt``."""
    nu = params.rotor_speed(sign)
    rows = [[rest_state(params, f, sign) for f in grid]]
    if alt:
        for _, kw in ALT_STARTS:
            kw = dict(kw)
            phase = kw.pop("phase", 0.0)
            v = kw.pop("v", 0.0)
            rows.append([
                make_state(params, phi1=phase, phi2=phase + f, v1=v, v2=v,
                           rotor_speeds=(nu, nu), **kw)
                for f in grid
            ])
    return np.array(rows, dtype=np.float64).reshape(len(rows), grid.size, STATE_SIZE)


def _convergence(window: NDArray[np.float64], tol: NDArray[np.float64]):
    """``window`` is (n_agree + 1, N) of chunk means; returns (passed, residual)."""
    d = np.abs(np.diff(window, axis=0))
    prev, nxt = d[:-1], d[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(prev > 0.0, nxt / prev, np.where(nxt > 0.0, np.inf, 0.0))
    rho = np.minimum(ratio.max(axis=0), 0.9)
    extrapolated = d[-1] * rho / (1.0 - rho)
    residual = np.maximum(d.max(axis=0), extrapolated)
    return residual <= tol, residual


def compute_velocity_map(
    params: VibroParams | None = None,
    *,
    grid: ArrayLike | None = None,
    n_phi: int | None = None,
    settings: MapSettings | None = None,
    progress: bool = False,
) -> VelocityMap:
    """Measure the exact steady-state map (no caching; see :func:`exact_velocity_map`).

    Parameters
    ----------
    params: plant parameters (default: the prototype).
    grid: phase shifts, strictly increasing from 0 to pi; or ``n_phi`` for a uniform grid;
        default :func:`default_grid`.
    settings: steady-state detection settings (default :class:`MapSettings`).
    progress: print a line every 50 chunks.
    """
    params = VibroParams.prototype() if params is None else params
    settings = MapSettings() if settings is None else settings
    g = _check_grid(grid, n_phi)
    n = g.size
    t_start = time.perf_counter()
    alt = settings.check_uniqueness
    n_starts = 1 + (len(ALT_STARTS) if alt else 0)
    states = np.concatenate(
        [_initial_states(params, g, s, alt).reshape(-1, STATE_SIZE) for s in SIGNS]
    )
    n_sys = states.shape[0]
    per_sign = n_starts * n
    nus = np.repeat([params.rotor_speed(s) for s in SIGNS], per_sign)
    chunk_t = np.repeat([settings.chunk_periods * params.excitation_period(s) for s in SIGNS],
                        per_sign)
    speeds = np.repeat(nus[:, None, None], 2, axis=2)  # (N, 1, 2)
    durations = chunk_t[:, None]
    max_chunks = max(settings.n_agree + 1,
                     math.ceil(settings.max_periods / settings.chunk_periods))
    hist = np.empty((max_chunks, n_sys))
    conv_chunk = np.full(n_sys, -1, dtype=np.int64)
    # results of each run, frozen at the chunk where it first passes the convergence test
    final = np.full(n_sys, np.nan)
    amplitude = np.full(n_sys, np.nan)
    stuck = np.full((n_sys, 2), np.nan)
    switches = np.full(n_sys, np.nan)
    residual = np.full(n_sys, np.inf)
    tol = np.full(n_sys, np.inf)
    k = -1
    for k in range(max_chunks):
        result = advance_batch(params, states, speeds, durations)
        states = result.states
        hist[k] = result.mean_velocity
        last = k == max_chunks - 1
        if k >= settings.n_agree:
            tol_k = settings.rtol * np.abs(hist[k]) + settings.atol
            passed, res_k = _convergence(hist[k - settings.n_agree:k + 1], tol_k)
            new = (conv_chunk < 0) & (passed | last)
            conv_chunk[new & passed] = k
            final[new] = hist[k, new]
            amplitude[new] = result.amplitude[new]
            stuck[new] = result.stuck_fraction[new]
            switches[new] = result.n_switches[new]
            residual[new] = res_k[new]
            tol[new] = tol_k[new]
            if progress and k % 50 == 0:
                print(f"  chunk {k}: {int((conv_chunk >= 0).sum())}/{n_sys} converged")
            if np.all(conv_chunk >= 0):
                break
    n_chunks = k + 1
    hist = hist[:n_chunks]
    converged = conv_chunk >= 0
    # a run is settled from the end of the last chunk (up to its freezing) outside the band
    used = np.arange(n_chunks)[:, None] <= np.where(converged, conv_chunk, n_chunks - 1)
    band = settings.settle_rtol * np.abs(final) + settings.settle_atol
    outside = used & (np.abs(hist - final) > band)
    last_out = np.where(outside.any(axis=0),
                        n_chunks - 1 - np.argmax(outside[::-1], axis=0), -1)
    settle = (last_out + 1) * chunk_t
    conv_time = np.where(conv_chunk >= 0, (conv_chunk + 1) * chunk_t, np.nan)
    periods = settings.chunk_periods

    def shaped(a: NDArray[Any]) -> NDArray[Any]:
        return a.reshape(len(SIGNS), n_starts, n, *a.shape[1:])

    vel = shaped(final)
    conv = shaped(converged)
    tol_s = shaped(tol)
    if alt:
        dev = np.abs(vel[:, 1:] - vel[:, :1])
        unique = np.all(conv[:, 1:] & (dev <= 10.0 * tol_s[:, :1]), axis=1)
        velocity_alt = vel[:, 1:]
        converged_alt = conv[:, 1:]
    else:
        unique = np.ones((len(SIGNS), n), dtype=bool)
        velocity_alt = np.zeros((len(SIGNS), 0, n))
        converged_alt = np.zeros((len(SIGNS), 0, n), dtype=bool)
    elapsed = time.perf_counter() - t_start
    meta = {
        "format_version": FORMAT_VERSION,
        "params": _params_dict(params),
        "settings": asdict(settings),
        "grid_sha256": _grid_hash(g),
        "key": _map_key(params, g, settings),
        "code_version": _code_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "compute_seconds": elapsed,
        "n_chunks": n_chunks,
        "alt_starts": [name for name, _ in ALT_STARTS] if alt else [],
        "signs": list(SIGNS),
        "definition": "start from rest, phi1 = 0, phi2 = phi0; see vibrobot_env.exact_map",
    }
    vmap = VelocityMap(
        params=params,
        phi0_grid=g,
        velocity_grid=vel[:, 0].copy(),
        amplitude_grid=shaped(amplitude)[:, 0].copy(),
        settle_time=shaped(settle)[:, 0].copy(),
        converge_time=shaped(conv_time)[:, 0].copy(),
        converged=conv[:, 0].copy(),
        residual=shaped(residual)[:, 0].copy(),
        tolerance=tol_s[:, 0].copy(),
        unique=unique,
        velocity_alt=velocity_alt.copy(),
        converged_alt=converged_alt.copy(),
        stuck_fraction=shaped(stuck)[:, 0].copy(),
        switches_per_period=shaped(switches)[:, 0] / periods,
        meta=meta,
    )
    vmap.warn_if_suspect()
    return vmap


# ============================================================================ the map
@dataclass(frozen=True, eq=False)
class VelocityMap:
    """The exact ODE's steady velocity and amplitude on a phi0 grid, for both detuning signs.

    Array fields have rows ordered as :data:`SIGNS` = (+1, -1) (see the module docstring for
    their meaning).  Use :meth:`velocity`, :meth:`amplitude`, :attr:`v_min`, :attr:`v_max` and
    :meth:`controls_for`; :meth:`row` gives the row index of a detuning sign.
    """

    params: VibroParams
    phi0_grid: NDArray[np.float64]
    velocity_grid: NDArray[np.float64]
    amplitude_grid: NDArray[np.float64]
    settle_time: NDArray[np.float64]
    converge_time: NDArray[np.float64]
    converged: NDArray[np.bool_]
    residual: NDArray[np.float64]
    tolerance: NDArray[np.float64]
    unique: NDArray[np.bool_]
    velocity_alt: NDArray[np.float64]
    converged_alt: NDArray[np.bool_]
    stuck_fraction: NDArray[np.float64]
    switches_per_period: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        g = np.asarray(self.phi0_grid, dtype=np.float64)
        n = g.size
        if g.ndim != 1 or n < 3 or np.any(np.diff(g) <= 0.0):
            raise ValueError("phi0_grid must be a strictly increasing 1-d array of >= 3 nodes")
        if abs(g[0]) > 1e-12 or abs(g[-1] - math.pi) > 1e-12:
            raise ValueError(f"phi0_grid must span [0, pi], got [{g[0]!r}, {g[-1]!r}]")
        shapes = {
            "velocity_grid": (2, n), "amplitude_grid": (2, n), "settle_time": (2, n),
            "converge_time": (2, n), "converged": (2, n), "residual": (2, n),
            "tolerance": (2, n), "unique": (2, n), "stuck_fraction": (2, n, 2),
            "switches_per_period": (2, n),
        }
        for name in ("phi0_grid", *shapes, "velocity_alt", "converged_alt"):
            dtype = np.bool_ if name in ("converged", "unique", "converged_alt") else np.float64
            arr = np.array(getattr(self, name), dtype=dtype)
            if name in shapes and arr.shape != shapes[name]:
                raise ValueError(f"{name} must have shape {shapes[name]}, got {arr.shape}")
            if name in ("velocity_alt", "converged_alt") and (
                arr.ndim != 3 or arr.shape[0] != 2 or arr.shape[2] != n
            ):
                raise ValueError(f"{name} must have shape (2, A, {n}), got {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        for name in ("velocity_grid", "amplitude_grid"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be finite")

    # ------------------------------------------------------------------ basics
    @staticmethod
    def row(detuning_sign: int) -> int:
        """Row index of a detuning sign in the map arrays (+1 -> 0, -1 -> 1)."""
        return SIGNS.index(check_detuning_sign(detuning_sign))

    @cached_property
    def _interp(self) -> dict[str, tuple[Any, Any]]:
        from scipy.interpolate import PchipInterpolator  # lazy: keeps the package import fast

        g = self.phi0_grid
        return {
            "velocity": tuple(PchipInterpolator(g, self.velocity_grid[r]) for r in range(2)),
            "amplitude": tuple(PchipInterpolator(g, self.amplitude_grid[r]) for r in range(2)),
        }

    def _evaluate(self, what: str, phi0: ArrayLike, detuning_sign: ArrayLike):
        phi = reduce_phase_shift(phi0)
        sign = _check_signs(detuning_sign)
        phi, sign = np.broadcast_arrays(phi, sign)
        f_pos, f_neg = self._interp[what]
        out = np.where(sign == SIGNS[0], f_pos(phi), f_neg(phi))
        return float(out) if out.ndim == 0 else out

    def velocity(self, phi0: ArrayLike, detuning_sign: ArrayLike) -> float | NDArray[np.float64]:
        """Steady average velocity of the exact ODE at phase shift(s) ``phi0`` [rad].

        PCHIP interpolation of the grid (exact at the nodes).  ``phi0`` may be any finite
        value: it is reduced to ``[0, pi]`` by :func:`reduce_phase_shift`.  ``phi0`` and
        ``detuning_sign`` (+1/-1) broadcast; a float is returned for scalar input.
        """
        return self._evaluate("velocity", phi0, detuning_sign)

    def amplitude(self, phi0: ArrayLike, detuning_sign: ArrayLike) -> float | NDArray[np.float64]:
        """Steady spring amplitude (half deflection), interpolated like :meth:`velocity`."""
        return self._evaluate("amplitude", phi0, detuning_sign)

    @property
    def v_max(self) -> float:
        """Most positive steady velocity over phi0 and both signs (a node value)."""
        return float(self.velocity_grid.max())

    @property
    def v_min(self) -> float:
        """Most negative steady velocity over phi0 and both signs (a node value)."""
        return float(self.velocity_grid.min())

    def branch_range(self, detuning_sign: int) -> tuple[float, float]:
        """(min, max) steady velocity of one detuning sign over phi0 in [0, pi]."""
        v = self.velocity_grid[self.row(detuning_sign)]
        return float(v.min()), float(v.max())

    # ------------------------------------------------------------------ inverse
    @cached_property
    def _pieces(self) -> list[tuple[int, int, int, bool]]:
        """Maximal strictly monotone node runs ``(row, i0, i1, primary)``."""
        pieces = []
        for r in range(2):
            v = self.velocity_grid[r]
            d = np.sign(np.diff(v))
            runs = []
            i0 = 0
            for i in range(1, d.size + 1):
                if i == d.size or d[i] != d[i0]:
                    if d[i0] != 0.0:
                        runs.append((i0, i))
                    i0 = i
            j = int(np.argmax(np.abs(v)))
            containing = [(a, b) for a, b in runs if a <= j <= b]
            primary = max(containing, key=lambda ab: abs(v[ab[1]] - v[ab[0]]), default=None)
            pieces += [(r, a, b, (a, b) == primary) for a, b in runs]
        return pieces

    def monotone_part(self, detuning_sign: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """The primary monotone part of a branch: ``((phi0_lo, phi0_hi), (v_lo, v_hi))``.

        It is the longest run of nodes with strictly monotone velocity that contains the node
        of largest ``|velocity|`` (the maximum-speed end, phi0 = pi at the prototype).
        """
        r = self.row(detuning_sign)
        for row, a, b, primary in self._pieces:
            if row == r and primary:
                v = self.velocity_grid[r, [a, b]]
                return (float(self.phi0_grid[a]), float(self.phi0_grid[b])), (
                    float(v.min()), float(v.max()))
        raise ValueError(f"the detuning sign {detuning_sign} branch has no monotone part")

    def _invert_piece(self, piece: tuple[int, int, int, bool],
                      target: NDArray[np.float64]) -> NDArray[np.float64]:
        r, a, b, _ = piece
        phi = self.phi0_grid[a:b + 1]
        v = self.velocity_grid[r, a:b + 1]
        if v[-1] < v[0]:
            phi, v = phi[::-1], v[::-1]
        j = np.clip(np.searchsorted(v, target, side="right") - 1, 0, v.size - 2)
        lo, hi = phi[j].copy(), phi[j + 1].copy()
        f = self._interp["velocity"][r]
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            below = f(mid) < target
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        out = 0.5 * (lo + hi)
        exact = v[j] == target
        out = np.where(exact, phi[j], out)
        return np.where(v[j + 1] == target, phi[j + 1], out)

    def controls_for(self, v_target: ArrayLike) -> Controls:
        """Invert the map: rotor settings whose exact steady velocity is ``v_target``.

        Returns :class:`vibrobot_env.averaged.Controls` (``phi0`` in [0, pi],
        ``detuning_sign``, ``saturated``), with Python scalars for scalar input and arrays of
        the target's shape otherwise.

        Rule.  Each branch (detuning sign) is split into maximal strictly monotone runs of
        nodes; its *primary* part is the run containing the maximum-speed node (at the
        prototype: phi0 from the local minimum near 0.23 rad up to pi for +1, from the local
        maximum near 0.34 rad up to pi for -1; the exact velocity is not monotone below those).
        The *forward* branch is the one reaching the largest velocity (+1 at the prototype),
        the *backward* branch the one reaching the most negative (-1).

        1. A target covered by a primary part is inverted there; if both cover it, the forward
           branch is used for ``v_target >= 0`` and the backward branch otherwise.
        2. Otherwise (a gap between the primary parts; at the prototype about
           0.079 < v < 0.098) the first other monotone run that covers it is used, same branch
           preference, larger phi0 first (at the prototype: sign -1, phi0 ~ 0.18-0.2 rad, in
           the stick-slip region).
        3. Otherwise the target is unreachable and the controls of the nearest reachable node
           velocity are returned with ``saturated = True``: ``v_max`` above the range,
           ``v_min`` below it.

        So ``saturated`` is True exactly where ``v_target`` lies outside the union of the
        branches' velocity ranges (``[v_min, v_max]`` at the prototype).  Within a run the
        PCHIP interpolant is monotone and is inverted by bisection to machine precision, so
        ``velocity(controls.phi0, controls.detuning_sign) == v_target`` up to ~1e-15.

        Raises
        ------
        ValueError: for NaN or infinite targets (naming the value).
        """
        t = np.asarray(v_target, dtype=np.float64)
        if not np.all(np.isfinite(t)):
            bad = t[~np.isfinite(t)].flat[0]
            raise ValueError(f"v_target must be finite, got {bad!r}")
        flat = t.reshape(-1)
        phi = np.zeros(flat.size)
        row = np.zeros(flat.size, dtype=np.int64)
        done = np.zeros(flat.size, dtype=bool)
        forward = int(np.argmax(self.velocity_grid.max(axis=1)))
        backward = int(np.argmin(self.velocity_grid.min(axis=1)))
        g, vg = self.phi0_grid, self.velocity_grid

        def order(pref: int) -> list[tuple[int, int, int, bool]]:
            return sorted(self._pieces,
                          key=lambda p: (not p[3], p[0] != pref, -g[p[1]]))

        for pref, select in ((forward, flat >= 0.0), (backward, flat < 0.0)):
            for piece in order(pref):
                r, a, b, _ = piece
                lo, hi = sorted((vg[r, a], vg[r, b]))
                m = select & ~done & (flat >= lo) & (flat <= hi)
                if m.any():
                    phi[m] = self._invert_piece(piece, flat[m])
                    row[m] = r
                    done |= m
        saturated = ~done
        if saturated.any():
            nodes = vg.reshape(-1)
            for i in np.flatnonzero(saturated):
                row[i], j = divmod(int(np.argmin(np.abs(nodes - flat[i]))), g.size)
                phi[i] = g[j]
        sign = np.asarray(SIGNS, dtype=np.int64)[row]
        if t.ndim == 0:
            return Controls(phi0=float(phi[0]), detuning_sign=int(sign[0]),
                            saturated=bool(saturated[0]))
        return Controls(phi0=phi.reshape(t.shape), detuning_sign=sign.reshape(t.shape),
                        saturated=saturated.reshape(t.shape))

    # ------------------------------------------------------------------ diagnostics, I/O
    def warn_if_suspect(self) -> None:
        """Warn (RuntimeWarning) about non-converged points or coexisting attractors."""
        for r, s in enumerate(SIGNS):
            bad = np.flatnonzero(~self.converged[r])
            if bad.size:
                warnings.warn(
                    f"exact map, detuning sign {s:+d}: {bad.size} phi0 node(s) did not reach a "
                    f"steady state within {self.meta.get('settings', {}).get('max_periods')} "
                    f"periods (first at phi0 = {self.phi0_grid[bad[0]]:.6g})",
                    RuntimeWarning, stacklevel=3,
                )
            multi = np.flatnonzero(~self.unique[r] & self.converged[r])
            if multi.size:
                warnings.warn(
                    f"exact map, detuning sign {s:+d}: other initial states reach a different "
                    f"steady velocity at {multi.size} phi0 node(s) (first at phi0 = "
                    f"{self.phi0_grid[multi[0]]:.6g}); the map follows the start from rest",
                    RuntimeWarning, stacklevel=3,
                )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the map in the format of the module docstring (atomically)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {
            "phi0": self.phi0_grid, "signs": np.asarray(SIGNS, dtype=np.int64),
            "velocity": self.velocity_grid, "amplitude": self.amplitude_grid,
            "settle_time": self.settle_time, "converge_time": self.converge_time,
            "converged": self.converged, "residual": self.residual,
            "tolerance": self.tolerance, "unique": self.unique,
            "velocity_alt": self.velocity_alt, "converged_alt": self.converged_alt,
            "stuck_fraction": self.stuck_fraction,
            "switches_per_period": self.switches_per_period,
            "meta": np.array(json.dumps(self.meta, sort_keys=True)),
        }
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez_compressed(fh, **arrays)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise


def load_velocity_map(source: str | os.PathLike[str] | Any) -> VelocityMap:
    """Read a map written by :meth:`VelocityMap.save` (a path or a binary file object).

    Raises ``ValueError`` if the file is unreadable, lacks an array, has another format
    version or inconsistent contents.
    """
    try:
        with np.load(source, allow_pickle=False) as z:
            missing = [k for k in _REQUIRED if k not in z.files]
            if missing:
                raise ValueError(f"missing array(s) {missing}")
            data = {k: z[k] for k in _REQUIRED}
        meta = json.loads(str(data["meta"]))
        if not isinstance(meta, dict):
            raise ValueError("meta is not a JSON object")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"format version {meta.get('format_version')!r}, expected {FORMAT_VERSION}"
            )
        if [int(s) for s in data["signs"]] != list(SIGNS):
            raise ValueError(f"signs {data['signs'].tolist()}, expected {list(SIGNS)}")
        params = VibroParams(**{k: float(meta["params"][k])
                                for k in ("eps", "alpha", "beta", "delta")})
        return VelocityMap(
            params=params, phi0_grid=data["phi0"], velocity_grid=data["velocity"],
            amplitude_grid=data["amplitude"], settle_time=data["settle_time"],
            converge_time=data["converge_time"], converged=data["converged"],
            residual=data["residual"], tolerance=data["tolerance"], unique=data["unique"],
            velocity_alt=data["velocity_alt"], converged_alt=data["converged_alt"],
            stuck_fraction=data["stuck_fraction"],
            switches_per_period=data["switches_per_period"], meta=meta,
        )
    except ValueError as exc:
        raise ValueError(f"not a valid exact map file ({source!r}): {exc}") from exc
    except Exception as exc:  # zip/IO/JSON/key errors of a damaged file
        raise ValueError(
            f"not a valid exact map file ({source!r}): {type(exc).__name__}: {exc}"
        ) from exc


# ============================================================================ caching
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


def _cache_file(key: str, directory: Path | None) -> Path:
    d = cache_dir() if directory is None else Path(directory)
    return d / "exact_map" / f"exact_map_v{FORMAT_VERSION}_{key[:24]}.npz"


def _matches(vmap: VelocityMap, key: str) -> bool:
    return vmap.meta.get("key") == key


def _load_packaged(key: str) -> VelocityMap | None:
    try:
        ref = resources.files("vibrobot_env").joinpath("data", DATA_FILE)
        with ref.open("rb") as fh:
            vmap = load_velocity_map(fh)
    except (OSError, ValueError) as exc:
        warnings.warn(f"packaged exact map {DATA_FILE} unusable ({exc}); recomputing",
                      RuntimeWarning, stacklevel=3)
        return None
    if not _matches(vmap, key):
        warnings.warn(f"packaged exact map {DATA_FILE} does not match the current settings; "
                      "recomputing (regenerate it with scripts/make_exact_map.py)",
                      RuntimeWarning, stacklevel=3)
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
    maps are computed with :func:`compute_velocity_map` and cached in memory and on disk
    (:func:`cache_dir`, or ``cache_directory``); ``cache=False`` bypasses both caches (and
    the packaged file).  A damaged or mismatching cache file is recomputed and overwritten.
    ``grid``/``n_phi``/``settings`` as in :func:`compute_velocity_map`.
    """
    params = VibroParams.prototype() if params is None else params
    settings = MapSettings() if settings is None else settings
    g = _check_grid(grid, n_phi)
    key = _map_key(params, g, settings)
    if not cache:
        return compute_velocity_map(params, grid=g, settings=settings)
    if key in _MEMORY:
        return _MEMORY[key]
    vmap = None
    if key == _map_key(VibroParams.prototype(), default_grid(), MapSettings()):
        vmap = _load_packaged(key)
    path = _cache_file(key, None if cache_directory is None else Path(cache_directory))
    if vmap is None and path.exists():
        try:
            vmap = load_velocity_map(path)
            if not _matches(vmap, key):
                raise ValueError("cache key mismatch")
        except ValueError as exc:
            warnings.warn(f"exact map cache file {path} unusable ({exc}); recomputing",
                          RuntimeWarning, stacklevel=2)
            vmap = None
    if vmap is None:
        vmap = compute_velocity_map(params, grid=g, settings=settings)
        try:
            vmap.save(path)
        except OSError as exc:
            warnings.warn(f"could not write exact map cache {path}: {exc}", RuntimeWarning,
                          stacklevel=2)
    _MEMORY[key] = vmap
    return vmap


# ============================================================================ comparison
def _averaged_steady(params: VibroParams, phi0: float, sign: int) -> tuple[float, float]:
    from vibrobot_env.averaged import steady_state

    try:
        st = steady_state(params, float(phi0), sign)
    except ValueError:
        return math.nan, math.nan
    return float(st.velocity), float(st.a)


def compare_with_averaged(
    vmap: VelocityMap | None = None,
    phi0s: ArrayLike = (math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi),
) -> list[dict[str, float]]:
    """Exact vs averaged steady velocity and amplitude at some phase shifts, both signs.

    Rows: ``phi0, sign, v_exact, v_averaged, v_error = v_averaged - v_exact, v_rel_error =
    v_error / v_exact`` (positive: the averaged model predicts a larger speed in the same
    direction; below -100 %: the opposite direction), ``a_exact, a_averaged, a_rel_error``;
    NaN where the averaged model has no steady state
    (:func:`vibrobot_env.averaged.steady_state` raises).
    """
    vmap = exact_velocity_map() if vmap is None else vmap
    rows = []
    for s in SIGNS:
        for f in np.atleast_1d(np.asarray(phi0s, dtype=np.float64)):
            ve, ae = vmap.velocity(f, s), vmap.amplitude(f, s)
            va, aa = _averaged_steady(vmap.params, f, s)
            rows.append({
                "phi0": float(f), "sign": s, "v_exact": ve, "v_averaged": va,
                "v_error": va - ve, "v_rel_error": (va - ve) / ve if ve else math.nan,
                "a_exact": ae, "a_averaged": aa,
                "a_rel_error": (aa - ae) / ae if ae else math.nan,
            })
    return rows


def _phi_label(phi: float) -> str:
    frac = phi / math.pi
    for num, den in ((0, 1), (1, 6), (1, 4), (1, 3), (1, 2), (2, 3), (3, 4), (5, 6), (1, 1)):
        if abs(frac - num / den) < 1e-12:
            if num == 0:
                return "0"
            top = "π" if num == 1 else f"{num}π"
            return top if den == 1 else f"{top}/{den}"
    return f"{phi:.4f}"


def comparison_markdown(rows: list[dict[str, float]]) -> str:
    """Format :func:`compare_with_averaged` rows as a Markdown table (relative errors are
    ``(averaged - exact) / exact``)."""
    def num(x: float, fmt: str, unit: str = "") -> str:
        return "—" if not math.isfinite(x) else format(x, fmt) + unit

    lines = [
        "| φ0 | Δ sign | V exact | V averaged | rel. error V | a exact | a averaged "
        "| rel. error a |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {_phi_label(r['phi0'])} | {r['sign']:+d} | {num(r['v_exact'], '.3f')} "
            f"| {num(r['v_averaged'], '.3f')} | {num(100 * r['v_rel_error'], '+.1f', ' %')} "
            f"| {num(r['a_exact'], '.3f')} | {num(r['a_averaged'], '.3f')} "
            f"| {num(100 * r['a_rel_error'], '+.1f', ' %')} |"
        )
    return "\n".join(lines)


def plot_exact_vs_averaged(
    ax: Any = None,
    vmap: VelocityMap | None = None,
    *,
    quantity: str = "velocity",
    n_points: int = 400,
) -> Any:
    """Plot the exact map against the averaged theory, versus phi0, both detuning signs.

    ``quantity`` is ``"velocity"`` or ``"amplitude"``.  Grid nodes are marked; the averaged
    curve is drawn where :func:`vibrobot_env.averaged.steady_state` has a solution.  Needs
    matplotlib (imported here).  Returns the axes.
    """
    if quantity not in ("velocity", "amplitude"):
        raise ValueError(f"quantity must be 'velocity' or 'amplitude', got {quantity!r}")
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(7, 4.5))
    vmap = exact_velocity_map() if vmap is None else vmap
    phi = np.linspace(0.0, math.pi, n_points)
    colors = {1: "tab:blue", -1: "tab:red"}
    k = 0 if quantity == "velocity" else 1
    for s in SIGNS:
        r = vmap.row(s)
        fine = getattr(vmap, quantity)(phi, s)
        nodes = (vmap.velocity_grid if k == 0 else vmap.amplitude_grid)[r]
        ax.plot(phi, fine, color=colors[s], lw=1.8, label=f"exact ODE, Δ sign {s:+d}")
        ax.plot(vmap.phi0_grid, nodes, ".", color=colors[s], ms=2.5)
        avg = np.array([_averaged_steady(vmap.params, f, s)[k] for f in phi])
        ax.plot(phi, avg, "--", color=colors[s], lw=1.4, label=f"averaged (28)-(29), {s:+d}")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlim(0.0, math.pi)
    ax.set_xticks([0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi],
                  ["0", "π/4", "π/2", "3π/4", "π"])
    ax.set_xlabel("phase shift φ0 [rad]")
    ax.set_ylabel("steady velocity V [l / time unit]" if k == 0
                  else "spring amplitude a [l]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax
