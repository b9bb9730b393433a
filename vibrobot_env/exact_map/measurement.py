"""Measuring the exact map: the exact ODE run to its steady state at every grid point.

The exact stick-slip equations (6)-(8) are advanced with the closed-form core
(:func:`vibrobot_env.dynamics.advance_batch`).  For a phase shift ``phi0`` and a detuning sign
``s`` both rotors turn at ``nu = params.rotor_speed(s)`` with ``phi2 - phi1 = phi0``.  The
system starts at rest at the origin with ``phi1 = 0``, ``phi2 = phi0``
(:func:`~vibrobot_env.dynamics.rest_state`, the paper's zero initial conditions) and is
advanced in *chunks* of ``chunk_periods`` whole excitation periods ``2 pi / nu``.  After each
chunk its mean velocity ``m_k = (X(t_k) - X(t_{k-1})) / (t_k - t_{k-1})`` of the midpoint
``X = (x1 + x2)/2`` is recorded.

* **Converged** when the last ``n_agree`` consecutive differences ``|m_k - m_{k-1}|`` are all
  ``<= tol = rtol |m_k| + atol`` *and* the geometric extrapolation of the remaining error,
  ``|m_k - m_{k-1}| rho / (1 - rho)`` with ``rho`` the largest ratio of successive differences
  in that window (capped at 0.9), is ``<= tol`` too (so a slow exponential approach does not
  pass).  A run's results are frozen at the chunk where it first passes; a run that never
  passes is flagged ``converged = False`` and keeps the values of the horizon's last chunk.
* **velocity** is that chunk's mean; **amplitude** the amplitude of the half deflection
  ``y = (x2 - x1)/2`` at its end, ``sqrt(y^2 + (y'/nu)^2)`` (``a`` of eq. 12), sampled at
  rotor phase ``phi1 = 0`` (mod 2 pi) since every run lasts whole periods.
* **residual** is the final tolerance achieved (the larger of the last ``n_agree`` chunk
  differences and the extrapolated error), **tolerance** the ``tol`` it was compared with.
* **settle_time** is the end of the last chunk whose mean is *outside* the band
  ``settle_rtol |v| + settle_atol`` around the final velocity (0 if none; resolution one
  chunk); **converge_time** the end of the chunk at which the run converged (NaN if never).
* **unique**: the :data:`ALT_STARTS` run alongside; True where all of them converge to the rest
  start's velocity within ``10 tol`` (their velocities are kept in ``velocity_alt``).  This
  detects coexisting attractors reachable from very different states; it cannot prove
  uniqueness.

Defaults (:class:`~vibrobot_env.exact_map.identity.MapSettings`): chunks of 5 periods,
``rtol = 1e-6``, ``atol = 1e-8``, ``n_agree = 4``, horizon 5000 periods.  All grid points,
both signs and all starts advance together, one ``advance_batch`` call per chunk, until every
run has converged or the horizon is reached.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.dynamics import STATE_SIZE, advance_batch, make_state, rest_state
from vibrobot_env.exact_map.identity import (
    FORMAT_VERSION,
    SIGNS,
    MapSettings,
    grid_sha256,
    map_key,
    params_as_dict,
    resolve_grid,
)
from vibrobot_env.exact_map.velocity_map import VelocityMap
from vibrobot_env.params import VibroParams

__all__ = ["ALT_STARTS", "compute_velocity_map"]

#: Alternative initial states for the uniqueness check: (name, keyword arguments of
#: :func:`~vibrobot_env.dynamics.make_state` added to ``phi1 = 0, phi2 = phi0``).
ALT_STARTS: tuple[tuple[str, dict[str, float]], ...] = (
    ("rest, rotor phases advanced by pi", {"phase": math.pi}),
    ("moving forwards at v = +3, spring stretched y = +2", {"x1": -2.0, "x2": 2.0, "v": 3.0}),
    ("moving backwards at v = -3, spring compressed y = -2", {"x1": 2.0, "x2": -2.0, "v": -3.0}),
)


def compute_velocity_map(
    params: VibroParams | None = None,
    *,
    grid: ArrayLike | None = None,
    n_phi: int | None = None,
    settings: MapSettings | None = None,
    progress: bool = False,
) -> VelocityMap:
    """Measure the exact steady-state map (no caching; see
    :func:`~vibrobot_env.exact_map.exact_velocity_map`).

    Parameters
    ----------
    params: plant parameters (default: the prototype).
    grid: phase shifts, strictly increasing from 0 to pi; or ``n_phi`` for a uniform grid;
        default :func:`~vibrobot_env.exact_map.identity.default_grid`.
    settings: steady-state detection settings (default
        :class:`~vibrobot_env.exact_map.identity.MapSettings`).
    progress: print a line every 50 chunks.

    Warns (``RuntimeWarning``) about nodes that did not converge or whose alternative starts
    reach another velocity (:meth:`VelocityMap.warn_if_suspect`).
    """
    params = VibroParams.prototype() if params is None else params
    settings = MapSettings() if settings is None else settings
    g = resolve_grid(grid, n_phi)
    t_start = time.perf_counter()
    alt = settings.check_uniqueness
    n_starts = 1 + (len(ALT_STARTS) if alt else 0)
    states = np.concatenate([_initial_states(params, g, s, alt).reshape(-1, STATE_SIZE) for s in SIGNS])
    per_sign = n_starts * g.size
    nus = np.repeat([params.rotor_speed(s) for s in SIGNS], per_sign)
    chunk_t = np.repeat([settings.chunk_periods * params.excitation_period(s) for s in SIGNS], per_sign)
    runs = _advance_to_steady_state(params, states, nus, chunk_t, settings, progress)
    settle, conv_time = _settle_and_converge_times(runs, chunk_t, settings)

    def shaped(a: NDArray[Any]) -> NDArray[Any]:
        """Per-run values (N, ...) as (sign, start, node, ...); start 0 is the rest start."""
        return a.reshape(len(SIGNS), n_starts, g.size, *a.shape[1:])

    vel, conv, tol = shaped(runs.velocity), shaped(runs.converged), shaped(runs.tolerance)
    unique = _unique(vel, conv, tol) if alt else np.ones((len(SIGNS), g.size), dtype=bool)
    meta = _meta(params, g, settings, time.perf_counter() - t_start, runs.n_chunks, alt)
    vmap = VelocityMap(
        params=params,
        phi0_grid=g,
        velocity_grid=vel[:, 0].copy(),
        amplitude_grid=shaped(runs.amplitude)[:, 0].copy(),
        settle_time=shaped(settle)[:, 0].copy(),
        converge_time=shaped(conv_time)[:, 0].copy(),
        converged=conv[:, 0].copy(),
        residual=shaped(runs.residual)[:, 0].copy(),
        tolerance=tol[:, 0].copy(),
        unique=unique,
        velocity_alt=vel[:, 1:].copy(),
        converged_alt=conv[:, 1:].copy(),
        stuck_fraction=shaped(runs.stuck_fraction)[:, 0].copy(),
        switches_per_period=shaped(runs.switches)[:, 0] / settings.chunk_periods,
        meta=meta,
    )
    vmap.warn_if_suspect()
    return vmap


def _initial_states(
    params: VibroParams, grid: NDArray[np.float64], sign: int, alt: bool
) -> NDArray[np.float64]:
    """States (A, n, 8): the rest start, then the ALT_STARTS if ``alt``."""
    nu = params.rotor_speed(sign)
    rows = [[rest_state(params, f, sign) for f in grid]]
    if alt:
        for _, kw in ALT_STARTS:
            kw = dict(kw)
            phase = kw.pop("phase", 0.0)
            v = kw.pop("v", 0.0)
            rows.append(
                [
                    make_state(params, phi1=phase, phi2=phase + f, v1=v, v2=v, rotor_speeds=(nu, nu), **kw)
                    for f in grid
                ]
            )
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


@dataclass
class _Runs:
    """Results of the N runs (sign x start x node, flattened), each frozen at the chunk where
    it first passed the convergence test (or at the last chunk)."""

    history: NDArray[np.float64]  # (n_chunks, N) chunk means
    converged_chunk: NDArray[np.int64]  # chunk index of convergence, -1: never
    velocity: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    stuck_fraction: NDArray[np.float64]  # (N, 2)
    switches: NDArray[np.float64]  # per chunk
    residual: NDArray[np.float64]
    tolerance: NDArray[np.float64]

    @property
    def n_chunks(self) -> int:
        return self.history.shape[0]

    @property
    def converged(self) -> NDArray[np.bool_]:
        return self.converged_chunk >= 0


def _advance_to_steady_state(
    params: VibroParams,
    states: NDArray[np.float64],
    nus: NDArray[np.float64],
    chunk_t: NDArray[np.float64],
    settings: MapSettings,
    progress: bool,
) -> _Runs:
    """Advance every run (rotor speed ``nus``, chunks of duration ``chunk_t``) chunk by chunk,
    one ``advance_batch`` call each, until all have converged or the horizon is reached;
    freeze each run's results at its convergence."""
    n_sys = states.shape[0]
    speeds = np.repeat(nus[:, None, None], 2, axis=2)  # (N, 1, 2)
    durations = chunk_t[:, None]
    max_chunks = max(settings.n_agree + 1, math.ceil(settings.max_periods / settings.chunk_periods))
    hist = np.empty((max_chunks, n_sys))
    runs = _Runs(
        history=hist,
        converged_chunk=np.full(n_sys, -1, dtype=np.int64),
        velocity=np.full(n_sys, np.nan),
        amplitude=np.full(n_sys, np.nan),
        stuck_fraction=np.full((n_sys, 2), np.nan),
        switches=np.full(n_sys, np.nan),
        residual=np.full(n_sys, np.inf),
        tolerance=np.full(n_sys, np.inf),
    )
    k = -1
    for k in range(max_chunks):
        result = advance_batch(params, states, speeds, durations)
        states = result.states
        hist[k] = result.mean_velocity
        if k < settings.n_agree:
            continue
        tol_k = settings.rtol * np.abs(hist[k]) + settings.atol
        passed, res_k = _convergence(hist[k - settings.n_agree : k + 1], tol_k)
        new = (runs.converged_chunk < 0) & (passed | (k == max_chunks - 1))
        runs.converged_chunk[new & passed] = k
        runs.velocity[new] = hist[k, new]
        runs.amplitude[new] = result.amplitude[new]
        runs.stuck_fraction[new] = result.stuck_fraction[new]
        runs.switches[new] = result.n_switches[new]
        runs.residual[new] = res_k[new]
        runs.tolerance[new] = tol_k[new]
        if progress and k % 50 == 0:
            print(f"  chunk {k}: {int(runs.converged.sum())}/{n_sys} converged")
        if np.all(runs.converged):
            break
    runs.history = hist[: k + 1]
    return runs


def _settle_and_converge_times(
    runs: _Runs, chunk_t: NDArray[np.float64], settings: MapSettings
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``settle_time`` (end of the last chunk, up to the freezing one, outside the settling
    band) and ``converge_time`` (NaN where the run never converged) of every run."""
    hist, n_chunks, converged = runs.history, runs.n_chunks, runs.converged
    used = np.arange(n_chunks)[:, None] <= np.where(converged, runs.converged_chunk, n_chunks - 1)
    band = settings.settle_rtol * np.abs(runs.velocity) + settings.settle_atol
    outside = used & (np.abs(hist - runs.velocity) > band)
    last_out = np.where(outside.any(axis=0), n_chunks - 1 - np.argmax(outside[::-1], axis=0), -1)
    settle = (last_out + 1) * chunk_t
    conv_time = np.where(converged, (runs.converged_chunk + 1) * chunk_t, np.nan)
    return settle, conv_time


def _unique(vel: NDArray[np.float64], conv: NDArray[np.bool_], tol: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(sign, node): every alternative start converged to the rest start's velocity within
    ``10 tol``; the arrays are (sign, start, node) with start 0 the rest start."""
    dev = np.abs(vel[:, 1:] - vel[:, :1])
    return np.all(conv[:, 1:] & (dev <= 10.0 * tol[:, :1]), axis=1)


def _code_version() -> str:
    try:
        from importlib.metadata import version

        return version("vibrobot")
    except Exception:
        return "unknown"


def _meta(
    params: VibroParams,
    grid: NDArray[np.float64],
    settings: MapSettings,
    elapsed: float,
    n_chunks: int,
    alt: bool,
) -> dict[str, Any]:
    """The ``meta`` record of a freshly measured map (stored in its file)."""
    return {
        "format_version": FORMAT_VERSION,
        "params": params_as_dict(params),
        "settings": asdict(settings),
        "grid_sha256": grid_sha256(grid),
        "key": map_key(params, grid, settings),
        "code_version": _code_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "compute_seconds": elapsed,
        "n_chunks": n_chunks,
        "alt_starts": [name for name, _ in ALT_STARTS] if alt else [],
        "signs": list(SIGNS),
        "definition": "start from rest, phi1 = 0, phi2 = phi0; see vibrobot_env.exact_map",
    }
