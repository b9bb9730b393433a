"""The statistics the deep-RL field reports, computed with ``rliable`` (the ``stats`` extra).

Agarwal et al., "Deep RL at the Edge of the Statistical Precipice" (NeurIPS 2021), and their
library ``rliable``: the interquartile mean (IQM) with stratified bootstrap confidence
intervals, performance profiles and sample-efficiency curves with interval bands.

Our metric is an **error** (per-episode mean ``|v - r| / v_top``): lower is better.  The data
of one algorithm is a matrix ``errors[name]`` of shape ``(n_runs, n_episodes)``: a row per
training run (seed), a column per held-out benchmark episode; the episodes play the part of
rliable's "tasks".  What rliable computes, exactly (``rliable.metrics``, ``rliable.library``):

* IQM: ``scipy.stats.trim_mean(errors, 0.25, axis=None)``: all ``n = n_runs * n_episodes``
  values pooled, ``int(0.25 n)`` of them cut from each end, the rest averaged (whole values
  are cut, no fractional weights; with fewer than 4 values it is the plain mean);
* mean: the mean over episodes of the per-episode mean over runs (= the grand mean);
* median: the median over episodes of the per-episode mean over runs;
* stratified bootstrap: every replicate redraws, *independently for each episode*,
  ``n_runs`` runs with replacement (the episodes are kept; ``task_bootstrap=False``); the
  interval is the percentile one (``np.percentile`` of the replicates at ``(1 - c) / 2`` and
  ``(1 + c) / 2``).

**Random state.**  rliable 1.2's ``StratifiedBootstrap.update_indices`` draws with the
*global* ``np.random.choice``: its ``random_state`` argument is passed to ``arch`` but never
used for the indices (and ``create_performance_profile`` does not take one).  Each function
here therefore seeds the global ``np.random`` with ``seed`` for the duration of the rliable
call and restores the previous state afterwards (:func:`_global_numpy_seed`): the results are
reproducible for a seed and the caller's ``np.random`` stream is left where it was.  The
global generator is process state, so do not run these functions concurrently in threads
that also use ``np.random``.

rliable and matplotlib are imported inside the functions, so importing this module does not
import them, and it needs neither torch nor SB3 nor Ray.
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
    "to_jsonable",
]

#: The aggregates of :func:`aggregate_errors`, in this order (rliable.metrics functions).
AGGREGATE_METRICS: tuple[str, ...] = ("iqm", "mean", "median")

#: The default axis label of the error.
ERROR_LABEL = r"error (mean $|v - r|\,/\,v_{top}$)"

ResampleMode = Literal["last", "best", "linear"]


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class IntervalEstimate:
    """A point estimate and its confidence interval ``[low, high]``."""

    point: float
    low: float
    high: float

    def as_dict(self) -> dict[str, float]:
        return {"point": self.point, "low": self.low, "high": self.high}


class ArrayResult:
    """Base of the array-valued results: the arrays are made read-only, ``==`` is identity
    (compare the fields with numpy) and :meth:`as_dict` gives plain lists."""

    def __post_init__(self) -> None:
        _freeze_arrays(self)

    def as_dict(self) -> dict[str, list[float | None]]:
        return {f.name: _floats(getattr(self, f.name)) for f in dataclasses.fields(self)}


@dataclass(frozen=True, eq=False)
class ProfileResult(ArrayResult):
    """A performance profile: the fraction of (run, episode) pairs with error <= tau."""

    thresholds: np.ndarray
    fraction: np.ndarray
    low: np.ndarray
    high: np.ndarray


@dataclass(frozen=True, eq=False)
class CurveResult(ArrayResult):
    """A sample-efficiency curve: the IQM of the error at each ``x``, with pointwise CIs."""

    x: np.ndarray
    iqm: np.ndarray
    low: np.ndarray
    high: np.ndarray


# --------------------------------------------------------------------------- helpers


def _freeze_arrays(obj: Any) -> None:
    for f in dataclasses.fields(obj):
        arr = np.array(getattr(obj, f.name), dtype=float)  # a copy, then read-only
        arr.setflags(write=False)
        object.__setattr__(obj, f.name, arr)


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
    if isinstance(reps, bool) or not isinstance(reps, int | np.integer) or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    if not (isinstance(confidence, int | float) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**32:
        raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}")


def _check_matrices(
    data: Mapping[str, Any], what: str, axes: str, ndims: tuple[int, ...] = (2,)
) -> dict[str, np.ndarray]:
    """Each value as a finite float array of ``ndims`` dimensions, none of them empty."""
    if not isinstance(data, Mapping) or not data:
        raise ValueError(f"{what} must be a non-empty mapping name -> array, got {data!r}")
    out: dict[str, np.ndarray] = {}
    for name, value in data.items():
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{what}[{name!r}] is not a numeric array: {exc}") from exc
        if arr.ndim not in ndims or arr.size < 1:
            raise ValueError(
                f"{what}[{name!r}] must be {axes} with at least one of each, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise ValueError(
                f"{what}[{name!r}] (shape {arr.shape}) has a non-finite value "
                f"{arr[tuple(bad)]!r} at {tuple(int(i) for i in bad)}"
            )
        out[str(name)] = arr
    return out


def _check_vector(value: Any, name: str, *, increasing: bool = False) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not a numeric array: {exc}") from exc
    if arr.ndim != 1 or arr.size < 1:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has a non-finite value: {arr!r}")
    if increasing and np.any(np.diff(arr) <= 0):
        raise ValueError(f"{name} must be strictly increasing, got {arr!r}")
    return arr


def _floats(values: Any) -> list[float | None]:
    """Plain floats, NaN as None (JSON has no NaN)."""
    return [None if math.isnan(v) else float(v) for v in np.asarray(values, dtype=float).ravel()]


def _bootstrap(
    data: Mapping[str, np.ndarray],
    func: Callable[[np.ndarray], np.ndarray],
    reps: int,
    confidence: float,
    seed: int,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's ``get_interval_estimates`` (percentile stratified bootstrap), seeded.

    Each algorithm gets its own seeded stream (``seed``), so an algorithm's interval does not
    depend on which other algorithms are in ``data`` or on their order.
    """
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


# --------------------------------------------------------------------------- statistics


def aggregate_errors(
    errors: Mapping[str, np.ndarray],
    *,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, dict[str, IntervalEstimate]]:
    """IQM, mean and median of each algorithm's errors, with stratified-bootstrap CIs.

    ``errors[name]``: shape ``(n_runs, n_episodes)``.  Returns ``{name: {"iqm": ..., "mean":
    ..., "median": ...}}`` (see the module docstring for rliable's exact definitions).  The
    three aggregates share one bootstrap (rliable evaluates the three on every replicate).
    """
    _check_options(reps, confidence, seed)
    data = _check_matrices(errors, "errors", "2-D (n_runs, n_episodes)")
    _, metrics = _rliable()
    funcs = {"iqm": metrics.aggregate_iqm, "mean": metrics.aggregate_mean, "median": metrics.aggregate_median}

    def aggregate(scores: np.ndarray) -> np.ndarray:
        return np.array([funcs[m](scores) for m in AGGREGATE_METRICS])

    points, intervals = _bootstrap(data, aggregate, reps, confidence, seed)
    return {
        name: {
            m: IntervalEstimate(
                float(points[name][i]), float(intervals[name][0, i]), float(intervals[name][1, i])
            )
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
    """The fraction of (run, episode) pairs with ``error <= tau`` at each threshold, with CIs.

    rliable's ``create_performance_profile`` with a ``custom_profile_func``: its default
    profile counts ``score > tau``, and negating errors and thresholds would count
    ``error < tau`` (a tie at ``tau`` would be missed), so the profile here counts
    ``error <= tau`` directly and rliable does the stratified bootstrap.  The fraction is
    non-decreasing in ``tau``.  (The global ``np.random`` is seeded for rliable and restored,
    as in :func:`aggregate_errors`.)
    """
    _check_options(reps, confidence, seed)
    data = _check_matrices(errors, "errors", "2-D (n_runs, n_episodes)")
    taus = _check_vector(thresholds, "thresholds")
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
    """The IQM of the error at each ``x``, with stratified-bootstrap CIs (pointwise bands).

    ``curves[name]``: the error at the common ``x`` (environment steps or wall seconds; see
    :func:`resample_curve` for runs evaluated at different ``x``), either of shape
    ``(n_runs, n_points)`` (one number per run and point, e.g. its mean over the held-out
    episodes: the IQM is over runs) or ``(n_runs, n_episodes, n_points)`` (per episode: the
    IQM is over all (run, episode) pairs at each point, as :func:`aggregate_errors`).  As in
    rliable's sample-efficiency curves, each (episode and) point is a stratum: a replicate
    redraws the runs independently in each, so the band is a pointwise interval.  The values
    must be finite: keep ``x`` within the range where every run has been evaluated.
    """
    _check_options(reps, confidence, seed)
    data = _check_matrices(
        curves, "curves", "2-D (n_runs, n_points) or 3-D (n_runs, n_episodes, n_points)", (2, 3)
    )
    xs = _check_vector(x, "x", increasing=True)
    for name, arr in data.items():
        if arr.shape[-1] != xs.size:
            raise ValueError(
                f"curves[{name!r}] has {arr.shape[-1]} points (shape {arr.shape}), x has {xs.size}"
            )
    _rliable()
    import scipy.stats

    def iqm_per_point(scores: np.ndarray) -> np.ndarray:
        # rliable.metrics.aggregate_iqm is trim_mean(scores, 0.25, axis=None) of a (runs x
        # episodes) matrix; here the same call on the pooled (run, episode) values of every
        # point at once (a call per point is ~30x slower)
        pooled = scores.reshape(-1, scores.shape[-1])
        return scipy.stats.trim_mean(pooled, proportiontocut=0.25, axis=0)

    points, intervals = _bootstrap(data, iqm_per_point, reps, confidence, seed)
    return {name: CurveResult(xs, points[name], intervals[name][0], intervals[name][1]) for name in data}


def resample_curve(
    x_run: Sequence[float] | np.ndarray,
    y_run: Sequence[float] | np.ndarray,
    x_common: Sequence[float] | np.ndarray,
    *,
    mode: ResampleMode = "last",
) -> np.ndarray:
    """One run's curve ``y_run`` (evaluated at ``x_run``) on the grid ``x_common``.

    * ``"last"`` (default): the last evaluation at or before each ``x`` (carried forward):
      the error of the policy the run had at that point;
    * ``"best"``: the best (lowest) error of the evaluations at or before ``x`` (the running
      minimum, i.e. keeping the best checkpoint by the evaluation itself; optimistic);
    * ``"linear"``: linear interpolation between evaluations, the last value held after the
      final one.

    Before the first evaluation the value is NaN in every mode.  ``x_run`` must be strictly
    increasing; ``y_run`` finite.
    """
    xr = _check_vector(x_run, "x_run", increasing=True)
    yr = _check_vector(y_run, "y_run")
    if yr.size != xr.size:
        raise ValueError(f"y_run has {yr.size} values, x_run has {xr.size}")
    xc = _check_vector(x_common, "x_common")
    if mode not in ("last", "best", "linear"):
        raise ValueError(f"mode must be 'last', 'best' or 'linear', got {mode!r}")
    before = xc < xr[0]
    if mode == "linear":
        out = np.interp(xc, xr, yr)
    else:
        source = np.minimum.accumulate(yr) if mode == "best" else yr
        idx = np.searchsorted(xr, xc, side="right") - 1
        out = source[np.clip(idx, 0, None)]
    out = np.asarray(out, dtype=float)
    out[before] = np.nan
    return out


def stratified_mean_interval(
    groups: Sequence[Any],
    *,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[list[IntervalEstimate], IntervalEstimate]:
    """Percentile stratified-bootstrap CIs of each group's mean and of their unweighted mean.

    ``groups``: one 1-D array of per-episode values per group (stratum); groups may differ in
    size.  Every bootstrap replicate redraws, independently in each group, as many episodes
    as it has, with replacement; the overall replicate is the mean of the groups' replicates,
    so it is the stratified bootstrap of :mod:`agents.benchmarking.benchmark`'s ``overall`` (the
    unweighted mean over groups).  Returns ``([per group], overall)``; the points are the
    plain means.

    The draws are rliable's: its ``StratifiedBootstrap`` on the group's ``(n, 1)`` matrix
    draws each replicate's indices with ``np.random.choice(n, (n, 1))`` from the global
    ``np.random``, here seeded with ``seed + g`` for group ``g`` (and restored afterwards).
    The same indices are drawn here for all replicates in one call, which gives the same
    stream (a test checks the replicates against rliable's, bit for bit) without arch's
    per-replicate Python loop (about 0.4 ms a replicate).
    """
    _check_options(reps, confidence, seed)
    values = [_check_vector(g, f"groups[{i}]") for i, g in enumerate(groups)]
    if not values:
        raise ValueError("stratified_mean_interval needs at least one group")
    lo_q, hi_q = 100 * (1 - confidence) / 2, 100 * (1 + confidence) / 2
    draws = []
    per_group = []
    for g, v in enumerate(values):
        with _global_numpy_seed(seed + g):
            idx = np.random.choice(v.size, (int(reps), v.size), replace=True)  # noqa: NPY002
        means = v[idx].mean(axis=1)
        draws.append(means)
        lo, hi = np.percentile(means, [lo_q, hi_q])
        per_group.append(IntervalEstimate(float(np.mean(v)), float(lo), float(hi)))
    overall_draws = np.mean(np.stack(draws), axis=0)
    lo, hi = np.percentile(overall_draws, [lo_q, hi_q])
    point = float(np.mean([np.mean(v) for v in values]))
    return per_group, IntervalEstimate(point, float(lo), float(hi))


def first_crossing(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, level: float
) -> float | None:
    """The first ``x[i]`` with ``y[i] <= level`` (no interpolation between points); None if none.

    E.g. the wall time at which a curve first reaches 0.6 x the averaged controller's error.
    NaN values of ``y`` (before a run's first evaluation) never count as crossings.
    """
    xs = _check_vector(x, "x", increasing=True)
    try:
        ys = np.asarray(y, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"y is not a numeric array: {exc}") from exc
    if ys.shape != xs.shape:
        raise ValueError(f"y must have the shape of x {xs.shape}, got {ys.shape}")
    if not isinstance(level, int | float | np.floating | np.integer) or not math.isfinite(level):
        raise ValueError(f"level must be a finite number, got {level!r}")
    hits = np.flatnonzero(ys <= level)
    return float(xs[hits[0]]) if hits.size else None


# --------------------------------------------------------------------------- JSON


def to_jsonable(obj: Any) -> Any:
    """Results (dataclasses, dicts, arrays, numpy scalars) as plain JSON values; NaN -> None."""
    if isinstance(obj, IntervalEstimate | ProfileResult | CurveResult):
        return obj.as_dict()
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return None if math.isnan(obj) else float(obj)
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"to_jsonable: cannot convert {type(obj).__name__} {obj!r}")


# --------------------------------------------------------------------------- plots


def _save(fig: Any, path: str | Path) -> Path:
    # deferred: matplotlib (plot extra) is optional
    import matplotlib.pyplot as plt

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

    algorithms = list(aggregates)
    points = {a: np.array([aggregates[a][m].point for m in metrics]) for a in algorithms}
    intervals = {
        a: np.array([[aggregates[a][m].low for m in metrics], [aggregates[a][m].high for m in metrics]])
        for a in algorithms
    }
    labels = [m.upper() if m == "iqm" else m.capitalize() for m in metrics]
    with plt.style.context("default"):
        fig, _ = plot_utils.plot_interval_estimates(
            points,
            intervals,
            metric_names=labels,
            algorithms=algorithms,
            xlabel=xlabel,
            row_height=max(0.37, 1.6 / max(len(algorithms), 1)),
            xlabel_y_coordinate=-0.25,
        )
        return _save(fig, path)


def plot_performance_profiles(
    profiles: Mapping[str, ProfileResult],
    path: str | Path,
    *,
    xlabel: str = r"error threshold $\tau$",
) -> Path:
    """The performance profiles (fraction with error <= tau) with their bands; writes a PNG."""
    if not profiles:
        raise ValueError("profiles is empty")
    # deferred: matplotlib (plot extra), rliable (stats extra) are optional
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    with plt.style.context("default"):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for name, prof in profiles.items():  # rliable takes one tau list for all profiles
            plot_utils.plot_performance_profiles(
                {name: prof.fraction},
                prof.thresholds,
                performance_profile_cis={name: (prof.low, prof.high)},
                ax=ax,
                colors={name: f"C{list(profiles).index(name)}"},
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
