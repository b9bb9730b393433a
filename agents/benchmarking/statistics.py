"""rliable's statistics of the errors: IQM and bootstrap CIs, profiles, sample-efficiency curves.

``errors[name]`` has shape ``(n_runs, n_episodes)``; lower is better.  What rliable computes,
why the global ``np.random`` is seeded around each rliable call (rliable 1.2 draws from it),
and the modes of :func:`resample_curve`: docs/statistics.md.  rliable and matplotlib (optional
extras) are imported only when called.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

__all__ = [
    "AGGREGATE_METRICS",
    "ERROR_LABEL",
    "CurveResult",
    "IntervalEstimate",
    "ProfileResult",
    "aggregate_errors",
    "first_crossing",
    "performance_profile",
    "plot_interval_estimates",
    "plot_performance_profiles",
    "plot_sample_efficiency",
    "resample_curve",
    "sample_efficiency",
    "stratified_mean_interval",
]

#: The aggregates of :func:`aggregate_errors`, in this order (rliable.metrics functions).
AGGREGATE_METRICS: tuple[str, ...] = ("iqm", "mean", "median")

#: The default axis label of the error.
ERROR_LABEL = r"error (mean $|v - r|\,/\,v_{top}$)"

ResampleMode = Literal["last", "best", "linear"]
_MATRIX = "2-D (n_runs, n_episodes) with at least one of each"


@dataclass(frozen=True)
class IntervalEstimate:
    """A point estimate and its confidence interval ``[low, high]``."""

    point: float
    low: float
    high: float


class _ReadOnlyArrays:
    """The fields become read-only float arrays (copies); ``==`` is identity."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            arr = np.array(getattr(self, f.name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)


@dataclass(frozen=True, eq=False)
class ProfileResult(_ReadOnlyArrays):
    """A performance profile: the fraction of (run, episode) pairs with error <= tau."""

    thresholds: np.ndarray
    fraction: np.ndarray
    low: np.ndarray
    high: np.ndarray


@dataclass(frozen=True, eq=False)
class CurveResult(_ReadOnlyArrays):
    """A sample-efficiency curve: the IQM of the error at each ``x``, with pointwise CIs."""

    x: np.ndarray
    iqm: np.ndarray
    low: np.ndarray
    high: np.ndarray


def _rliable() -> tuple[Any, Any]:
    """``(rliable.library, rliable.metrics)``, or an ImportError that says what to install."""
    try:
        # deferred: rliable (stats extra) is optional
        from rliable import library, metrics
    except ImportError as exc:
        raise ImportError(
            "agents.benchmarking.statistics needs rliable: pip install 'vibrobot[stats]'"
        ) from exc
    except TypeError as exc:  # arch < 8 (which rliable 1.2 needs) fails to import on pandas 3
        raise ImportError(
            f"rliable failed to import ({exc}); rliable 1.2 needs arch < 8, which needs "
            "pandas < 3: pip install 'vibrobot[stats]'"
        ) from exc
    return library, metrics


@contextlib.contextmanager
def _global_numpy_seed(seed: int) -> Iterator[None]:
    """Seed the global ``np.random`` with ``seed`` inside the block; restore it after."""
    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002 -- rliable draws from the global RandomState
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _check_options(reps: int, confidence: float, seed: int) -> None:
    def is_int(v: Any) -> bool:
        return isinstance(v, int | np.integer) and not isinstance(v, bool)

    if not is_int(reps) or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    if not (isinstance(confidence, int | float) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if not is_int(seed) or not 0 <= seed < 2**32:
        raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}")


def _array(
    value: Any,
    name: str,
    shape: str = "a non-empty 1-D array",
    ndims: tuple[int, ...] = (1,),
    *,
    increasing: bool = False,
    finite: bool = True,
) -> np.ndarray:
    """``value`` as a float array of ``ndims`` dimensions, none empty; ``ValueError`` naming
    ``name`` and the shape, or the first non-finite value and where it is."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not a numeric array: {exc}") from exc
    if arr.ndim not in ndims or arr.size < 1:
        raise ValueError(f"{name} must be {shape}, got shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name} (shape {arr.shape}) has a non-finite value {arr[bad]!r} at {bad}")
    if increasing and np.any(np.diff(arr) <= 0):
        raise ValueError(f"{name} must be strictly increasing, got {arr!r}")
    return arr


def _matrices(
    data: Mapping[str, Any], what: str, shape: str, ndims: tuple[int, ...] = (2,)
) -> dict[str, np.ndarray]:
    if not isinstance(data, Mapping) or not data:
        raise ValueError(f"{what} must be a non-empty mapping name -> array, got {data!r}")
    return {str(k): _array(v, f"{what}[{k!r}]", shape, ndims) for k, v in data.items()}


def _bootstrap(
    data: Mapping[str, np.ndarray],
    func: Callable[[np.ndarray], np.ndarray],
    reps: int,
    confidence: float,
    seed: int,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's ``get_interval_estimates`` (percentile stratified bootstrap), each algorithm
    with its own stream seeded with ``seed``."""
    library, _ = _rliable()
    points: dict[str, np.ndarray] = {}
    intervals: dict[str, np.ndarray] = {}
    for name, scores in data.items():
        with _global_numpy_seed(seed):
            p, ci = library.get_interval_estimates(
                {name: scores},
                func,
                method="percentile",
                reps=int(reps),
                confidence_interval_size=float(confidence),
            )
        points[name] = np.asarray(p[name], dtype=float)
        intervals[name] = np.asarray(ci[name], dtype=float)
    return points, intervals


def aggregate_errors(
    errors: Mapping[str, np.ndarray], *, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> dict[str, dict[str, IntervalEstimate]]:
    """``{name: {"iqm", "mean", "median": IntervalEstimate}}`` of each ``(n_runs, n_episodes)``
    matrix, the three sharing one stratified bootstrap (docs/statistics.md)."""
    _check_options(reps, confidence, seed)
    data = _matrices(errors, "errors", _MATRIX)
    _, metrics = _rliable()
    funcs = {"iqm": metrics.aggregate_iqm, "mean": metrics.aggregate_mean, "median": metrics.aggregate_median}

    def aggregate(scores: np.ndarray) -> np.ndarray:
        return np.array([funcs[m](scores) for m in AGGREGATE_METRICS])

    points, cis = _bootstrap(data, aggregate, reps, confidence, seed)
    return {
        name: {
            m: IntervalEstimate(float(points[name][i]), float(cis[name][0, i]), float(cis[name][1, i]))
            for i, m in enumerate(AGGREGATE_METRICS)
        }
        for name in data
    }


def performance_profile(
    errors: Mapping[str, np.ndarray],
    thresholds: Sequence[float] | np.ndarray,
    *,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, ProfileResult]:
    """The fraction of (run, episode) pairs with ``error <= tau`` (ties count) at each
    threshold, with stratified-bootstrap CIs (rliable's profile with a custom count)."""
    _check_options(reps, confidence, seed)
    data = _matrices(errors, "errors", _MATRIX)
    taus = _array(thresholds, "thresholds")
    library, _ = _rliable()

    def fraction_at_most(scores: np.ndarray, tau_list: np.ndarray) -> np.ndarray:
        return np.mean(scores.reshape(-1, 1) <= np.asarray(tau_list).reshape(1, -1), axis=0)

    out: dict[str, ProfileResult] = {}
    for name, scores in data.items():
        with _global_numpy_seed(seed):
            profiles, cis = library.create_performance_profile(
                {name: scores},
                taus,
                custom_profile_func=fraction_at_most,
                method="percentile",
                reps=int(reps),
                confidence_interval_size=float(confidence),
            )
        ci = np.asarray(cis[name], dtype=float)
        out[name] = ProfileResult(taus, np.asarray(profiles[name], dtype=float), ci[0], ci[1])
    return out


def sample_efficiency(
    curves: Mapping[str, np.ndarray],
    x: Sequence[float] | np.ndarray,
    *,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, CurveResult]:
    """The IQM of the error at each ``x`` with pointwise stratified-bootstrap bands.

    ``curves[name]``: finite errors at the common ``x``, of shape ``(n_runs, n_points)`` (IQM
    over runs) or ``(n_runs, n_episodes, n_points)`` (IQM over (run, episode) pairs); see
    docs/statistics.md.
    """
    _check_options(reps, confidence, seed)
    shape = "2-D (n_runs, n_points) or 3-D (n_runs, n_episodes, n_points) with at least one of each"
    data = _matrices(curves, "curves", shape, (2, 3))
    xs = _array(x, "x", increasing=True)
    for name, arr in data.items():
        if arr.shape[-1] != xs.size:
            raise ValueError(
                f"curves[{name!r}] has {arr.shape[-1]} points (shape {arr.shape}), x has {xs.size}"
            )
    _rliable()
    import scipy.stats  # deferred: scipy.stats takes ~0.3 s to import, only needed here

    def iqm_per_point(scores: np.ndarray) -> np.ndarray:
        # rliable's aggregate_iqm (trim_mean of the pooled values) for every point at once
        return scipy.stats.trim_mean(scores.reshape(-1, scores.shape[-1]), proportiontocut=0.25, axis=0)

    points, cis = _bootstrap(data, iqm_per_point, reps, confidence, seed)
    return {name: CurveResult(xs, points[name], cis[name][0], cis[name][1]) for name in data}


def resample_curve(
    x_run: Sequence[float] | np.ndarray,
    y_run: Sequence[float] | np.ndarray,
    x_common: Sequence[float] | np.ndarray,
    *,
    mode: ResampleMode = "last",
) -> np.ndarray:
    """One run's curve ``y_run`` (at strictly increasing ``x_run``) on the grid ``x_common``:
    ``"last"`` evaluation at or before each ``x``, running ``"best"`` (minimum), or
    ``"linear"`` interpolation; NaN before the first evaluation (docs/statistics.md)."""
    xr = _array(x_run, "x_run", increasing=True)
    yr = _array(y_run, "y_run")
    if yr.size != xr.size:
        raise ValueError(f"y_run has {yr.size} values, x_run has {xr.size}")
    xc = _array(x_common, "x_common")
    if mode not in ("last", "best", "linear"):
        raise ValueError(f"mode must be 'last', 'best' or 'linear', got {mode!r}")
    if mode == "linear":
        out = np.interp(xc, xr, yr)
    else:
        source = np.minimum.accumulate(yr) if mode == "best" else yr
        out = source[np.clip(np.searchsorted(xr, xc, side="right") - 1, 0, None)]
    out = np.asarray(out, dtype=float)
    out[xc < xr[0]] = np.nan
    return out


def stratified_mean_interval(
    groups: Sequence[Any], *, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[list[IntervalEstimate], IntervalEstimate]:
    """Percentile stratified-bootstrap CIs of each group's mean and of their unweighted mean.

    ``groups``: one 1-D array of per-episode values per group (stratum; sizes may differ).
    Returns ``([per group], overall)``; the points are the plain means.  The draws are
    rliable's ``StratifiedBootstrap``'s for the seeds ``seed + g``, drawn for all replicates in
    one call (docs/statistics.md).
    """
    _check_options(reps, confidence, seed)
    values = [_array(g, f"groups[{i}]") for i, g in enumerate(groups)]
    if not values:
        raise ValueError("stratified_mean_interval needs at least one group")
    quantiles = [100 * (1 - confidence) / 2, 100 * (1 + confidence) / 2]
    draws = []
    per_group = []
    for g, v in enumerate(values):
        with _global_numpy_seed(seed + g):
            idx = np.random.choice(v.size, (int(reps), v.size), replace=True)  # noqa: NPY002
        draws.append(v[idx].mean(axis=1))
        lo, hi = np.percentile(draws[-1], quantiles)
        per_group.append(IntervalEstimate(float(np.mean(v)), float(lo), float(hi)))
    lo, hi = np.percentile(np.mean(np.stack(draws), axis=0), quantiles)
    point = float(np.mean([np.mean(v) for v in values]))
    return per_group, IntervalEstimate(point, float(lo), float(hi))


def first_crossing(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, level: float
) -> float | None:
    """The first ``x[i]`` with ``y[i] <= level`` (no interpolation; NaN never crosses), or None.

    E.g. the wall time at which a curve first reaches 0.6 x the averaged controller's error.
    """
    xs = _array(x, "x", increasing=True)
    ys = _array(y, "y", finite=False, ndims=(0, 1, 2, 3))
    if ys.shape != xs.shape:
        raise ValueError(f"y must have the shape of x {xs.shape}, got {ys.shape}")
    if not isinstance(level, int | float | np.floating | np.integer) or not math.isfinite(level):
        raise ValueError(f"level must be a finite number, got {level!r}")
    hits = np.flatnonzero(ys <= level)
    return float(xs[hits[0]]) if hits.size else None


def _save(fig: Any, path: str | Path) -> Path:
    import matplotlib.pyplot as plt  # deferred: matplotlib (plot extra) is optional

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out


def plot_interval_estimates(
    aggregates: Mapping[str, Mapping[str, IntervalEstimate]],
    path: str | Path,
    *,
    metrics: Sequence[str] = AGGREGATE_METRICS,
    xlabel: str = ERROR_LABEL,
) -> Path:
    """rliable's interval-estimate plot of :func:`aggregate_errors` results; writes a PNG."""
    if not aggregates:
        raise ValueError("aggregates is empty")
    for name, per_metric in aggregates.items():
        missing = [m for m in metrics if m not in per_metric]
        if missing:
            raise ValueError(f"aggregates[{name!r}] lacks {missing}")
    # deferred: matplotlib (plot extra), rliable (stats extra) are optional
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    names = list(aggregates)
    points = {a: np.array([aggregates[a][m].point for m in metrics]) for a in names}
    intervals = {
        a: np.array([[aggregates[a][m].low for m in metrics], [aggregates[a][m].high for m in metrics]])
        for a in names
    }
    with plt.style.context("default"):
        fig, _ = plot_utils.plot_interval_estimates(
            points,
            intervals,
            metric_names=[m.upper() if m == "iqm" else m.capitalize() for m in metrics],
            algorithms=names,
            xlabel=xlabel,
            row_height=max(0.37, 1.6 / max(len(names), 1)),
            xlabel_y_coordinate=-0.25,
        )
        return _save(fig, path)


def plot_performance_profiles(
    profiles: Mapping[str, ProfileResult], path: str | Path, *, xlabel: str = r"error threshold $\tau$"
) -> Path:
    """The performance profiles (fraction with error <= tau) with their bands; writes a PNG."""
    if not profiles:
        raise ValueError("profiles is empty")
    # deferred: matplotlib (plot extra), rliable (stats extra) are optional
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    with plt.style.context("default"):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for i, (name, prof) in enumerate(profiles.items()):  # rliable: one tau list for all
            plot_utils.plot_performance_profiles(
                {name: prof.fraction},
                prof.thresholds,
                performance_profile_cis={name: (prof.low, prof.high)},
                ax=ax,
                colors={name: f"C{i}"},
                xlabel=xlabel,
                ylabel=r"fraction of (run, episode) pairs with error $\leq \tau$",
                labelsize="large",
                ticklabelsize="medium",
                legend=False,
            )
        ax.legend()
        return _save(fig, path)


def plot_sample_efficiency(
    curves_results: Mapping[str, CurveResult],
    path: str | Path,
    *,
    xlabel: str = "environment steps",
    ylabel: str = f"IQM {ERROR_LABEL}",
    reference: Mapping[str, float] | None = None,
) -> Path:
    """The IQM curves with their interval bands; ``reference``: labelled horizontal lines
    (e.g. ``{"averaged controller": e, "0.6 x averaged": 0.6 * e}``).  Writes a PNG."""
    if not curves_results:
        raise ValueError("curves_results is empty")
    # deferred: matplotlib (plot extra), rliable (stats extra) are optional
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    with plt.style.context("default"):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for i, (name, res) in enumerate(curves_results.items()):
            plot_utils.plot_sample_efficiency_curve(
                res.x,
                {name: res.iqm},
                {name: (res.low, res.high)},
                algorithms=[name],
                colors={name: f"C{i}"},
                ax=ax,
                xlabel=xlabel,
                ylabel=ylabel,
                labelsize="large",
                ticklabelsize="medium",
                marker=".",
            )
        for j, (label, level) in enumerate((reference or {}).items()):
            ax.axhline(level, color="0.3", linestyle=("--", ":", "-.")[j % 3], linewidth=1, label=label)
        ax.legend()
        return _save(fig, path)
