"""Tracking metrics of a recorded :class:`~agents.evaluation.rollout.Rollout` (the benchmark's).

The definitions are in :mod:`agents.benchmarking.benchmark` (module docstring).
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from agents.evaluation.rollout import Rollout

__all__ = ["PHASE_CHANGE_TOL", "SETTLE_BAND", "STEADY_WINDOW", "segments", "tracking_metrics"]

#: Phase commands closer than this [rad] count as the same control (see ``control_changes``).
PHASE_CHANGE_TOL = 0.05
#: Default settling band, in units of v_top.
SETTLE_BAND = 0.05
#: Default number of final steps of a constant-target segment used for the steady-state error.
STEADY_WINDOW = 10


def segments(target: NDArray[np.float64]) -> list[tuple[int, int]]:
    """Constant-target runs ``[start, stop)`` of one episode's target sequence."""
    change = np.flatnonzero(np.diff(target) != 0.0) + 1
    bounds = [0, *change.tolist(), target.size]
    return list(itertools.pairwise(bounds))


def tracking_metrics(
    ro: Rollout,
    settle_band: float = SETTLE_BAND,
    steady_window: int = STEADY_WINDOW,
    phase_tol: float = PHASE_CHANGE_TOL,
) -> dict[str, NDArray[np.float64]]:
    """Per-episode metrics (arrays of length N); see :mod:`agents.benchmarking.benchmark` for definitions."""
    err = np.abs(ro.velocity - ro.target) / ro.v_top
    n, t_steps = err.shape
    mae = err.mean(axis=1)
    sse = np.zeros(n)
    settle = np.zeros(n)
    settled_frac = np.zeros(n)
    n_seg = np.zeros(n)
    t_start = np.concatenate([np.zeros((n, 1)), ro.time[:, :-1]], axis=1)
    for i in range(n):
        # a "segment" that changes again within steady_window steps (a ramp or a sinusoid
        # changes its target every step) has no steady state: it is left out; an episode
        # with no steady segment at all has NaN steady-state metrics
        segs = [(a, b) for a, b in segments(ro.target[i]) if b - a >= steady_window]
        if not segs:
            sse[i] = settle[i] = settled_frac[i] = np.nan
            continue
        s_err, s_time, s_ok = [], [], []
        for a, b in segs:
            e = err[i, a:b]
            w = min(steady_window, max(1, (b - a) // 3))
            s_err.append(e[-w:].mean())
            outside = np.flatnonzero(e > settle_band)
            if outside.size == 0:
                k, ok = 0, True
            elif outside[-1] == e.size - 1:
                k, ok = e.size, False
            else:
                k, ok = int(outside[-1]) + 1, True
            # time from the target change to the start of the first interval of the final
            # in-band run (censored at the segment's end when it never settles)
            end = t_start[i, a + k] if a + k < t_steps else ro.time[i, -1]
            s_time.append(end - t_start[i, a])
            s_ok.append(ok)
        sse[i] = float(np.mean(s_err))
        settle[i] = float(np.mean(s_time))
        settled_frac[i] = float(np.mean(s_ok))
        n_seg[i] = len(segs)
    dphase = np.abs(np.diff(ro.phase_command, axis=1)) > phase_tol
    dsign = np.diff(ro.sign, axis=1) != 0
    changes = (dphase | dsign).sum(axis=1).astype(np.float64)
    return {
        "mean_abs_error": mae,
        "steady_state_error": sse,
        "settling_time": settle,
        "settled_fraction": settled_frac,
        "control_changes": changes,
        "sign_changes": dsign.sum(axis=1).astype(np.float64),
        "collisions": (ro.terminal_event != 0).astype(np.float64),
        "max_deflection": np.abs(ro.deflection).max(axis=1),
        "segments": n_seg,
    }
