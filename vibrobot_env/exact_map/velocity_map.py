"""The exact steady-state map as a function: :class:`VelocityMap`.

It holds the measured grid (:mod:`vibrobot_env.exact_map.measurement`) for both detuning
signs and answers three questions:

* :meth:`VelocityMap.velocity`, :meth:`VelocityMap.amplitude` -- the steady velocity and spring
  amplitude at any phase shift.  The grid is interpolated by a monotone piecewise-cubic
  Hermite interpolant (PCHIP): exact at the nodes, monotone wherever the node values are, never
  overshooting them (so the extreme velocities :attr:`~VelocityMap.v_min`,
  :attr:`~VelocityMap.v_max` are node values).  With the default grid the interpolation error
  is below 2e-4 everywhere and below 3e-5 for phi0 > 0.6 (measured against a 2881-point map).
* Phase shifts outside ``[0, pi]`` are reduced (:func:`reduce_phase_shift`) by the exact
  symmetries of eqs. (6)-(8): ``2 pi``-periodicity, and ``phi0 -> 2 pi - phi0`` (i.e.
  ``-phi0``), which is the same robot with the bodies relabelled and time shifted by
  ``phi0 / nu`` -- the same steady velocity whenever the steady motion is unique (checked by
  the alternative starts of the measurement).
* :meth:`VelocityMap.controls_for` -- the inverse: rotor settings for a target velocity.

:meth:`VelocityMap.save` and :func:`load_velocity_map` use the file format of
:mod:`vibrobot_env.exact_map.file_format`.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.controls import Controls
from vibrobot_env.exact_map.file_format import (
    FILE_ARRAYS,
    invalid_map_file,
    read_map_file,
    write_map_file,
)
from vibrobot_env.exact_map.identity import SIGNS
from vibrobot_env.params import VibroParams, check_detuning_sign

__all__ = ["VelocityMap", "load_velocity_map", "reduce_phase_shift"]

TWO_PI = 2.0 * math.pi

#: VelocityMap field -> array name in the file, where they differ.
_FILE_NAMES = {"phi0_grid": "phi0", "velocity_grid": "velocity", "amplitude_grid": "amplitude"}
#: The array fields of VelocityMap, in the order of the file format (its per-point arrays,
#: renamed where the field name differs; ``signs`` and ``meta`` are not per-point arrays).
_ARRAY_FIELDS = tuple(
    {file: name for name, file in _FILE_NAMES.items()}.get(array, array)
    for array in FILE_ARRAYS
    if array not in ("signs", "meta")
)


# ============================================================================ phase handling
def reduce_phase_shift(phi0: ArrayLike) -> NDArray[np.float64]:
    """Map any finite phase shift to ``[0, pi]``: ``2 pi``-periodicity, then
    ``phi0 -> 2 pi - phi0`` (the bodies relabelled, see the module docstring).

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
    """``detuning_sign`` (scalar or array) as int64, each +1 or -1; ``ValueError`` naming a
    bad value otherwise."""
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


# ============================================================================ the map
@dataclass(frozen=True, eq=False)
class VelocityMap:
    """The exact ODE's steady velocity and amplitude on a phi0 grid, for both detuning signs.

    Array fields have rows ordered as :data:`~vibrobot_env.exact_map.identity.SIGNS` =
    (+1, -1); their meaning is defined in :mod:`vibrobot_env.exact_map.measurement`.  Use
    :meth:`velocity`, :meth:`amplitude`, :attr:`v_min`, :attr:`v_max` and :meth:`controls_for`;
    :meth:`row` gives the row index of a detuning sign.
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
            "velocity_grid": (2, n),
            "amplitude_grid": (2, n),
            "settle_time": (2, n),
            "converge_time": (2, n),
            "converged": (2, n),
            "residual": (2, n),
            "tolerance": (2, n),
            "unique": (2, n),
            "stuck_fraction": (2, n, 2),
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
                return (float(self.phi0_grid[a]), float(self.phi0_grid[b])), (float(v.min()), float(v.max()))
        raise ValueError(f"the detuning sign {detuning_sign} branch has no monotone part")

    def _invert_piece(
        self, piece: tuple[int, int, int, bool], target: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        r, a, b, _ = piece
        phi = self.phi0_grid[a : b + 1]
        v = self.velocity_grid[r, a : b + 1]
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

        Returns :class:`vibrobot_env.controls.Controls` (``phi0`` in [0, pi],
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
            return sorted(self._pieces, key=lambda p: (not p[3], p[0] != pref, -g[p[1]]))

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
            return Controls(phi0=float(phi[0]), detuning_sign=int(sign[0]), saturated=bool(saturated[0]))
        return Controls(
            phi0=phi.reshape(t.shape),
            detuning_sign=sign.reshape(t.shape),
            saturated=saturated.reshape(t.shape),
        )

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
                    RuntimeWarning,
                    stacklevel=3,
                )
            multi = np.flatnonzero(~self.unique[r] & self.converged[r])
            if multi.size:
                warnings.warn(
                    f"exact map, detuning sign {s:+d}: other initial states reach a different "
                    f"steady velocity at {multi.size} phi0 node(s) (first at phi0 = "
                    f"{self.phi0_grid[multi[0]]:.6g}); the map follows the start from rest",
                    RuntimeWarning,
                    stacklevel=3,
                )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the map to ``path`` in the file format, version 1
        (:mod:`vibrobot_env.exact_map.file_format`), atomically."""
        arrays = {_FILE_NAMES.get(name, name): getattr(self, name) for name in _ARRAY_FIELDS}
        write_map_file(path, arrays, self.meta)


def load_velocity_map(source: str | os.PathLike[str] | Any) -> VelocityMap:
    """Read a map written by :meth:`VelocityMap.save` (a path or a binary file object).

    Raises ``ValueError`` if the file is unreadable, lacks an array, has another format
    version or inconsistent contents.
    """
    arrays, meta = read_map_file(source)
    try:
        params = VibroParams(**{k: float(meta["params"][k]) for k in ("eps", "alpha", "beta", "delta")})
        return VelocityMap(
            params=params,
            meta=meta,
            **{name: arrays[_FILE_NAMES.get(name, name)] for name in _ARRAY_FIELDS},
        )
    except Exception as exc:  # inconsistent contents (shapes, parameters, ...)
        raise invalid_map_file(source, exc) from exc
