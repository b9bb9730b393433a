"""agents.benchmarking.statistics: rliable's IQM, stratified-bootstrap CIs, profiles and curves.

Expected values come from independent formulas (numpy sorting, hand counts, an enumeration
of every bootstrap resample), never from the module itself.
"""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
import scipy.stats

pytest.importorskip("rliable")

from agents.benchmarking import statistics as st

REPS = 300


def _errors(seed: int, n_runs: int, n_episodes: int, scale: float = 1.0) -> np.ndarray:
    return scale * np.random.default_rng(seed).gamma(2.0, 0.2, size=(n_runs, n_episodes))


def _same_state(a: tuple, b: tuple) -> bool:
    return a[0] == b[0] and np.array_equal(a[1], b[1]) and tuple(a[2:]) == tuple(b[2:])


# ----------------------------------------------------------------------------- aggregates


def test_point_estimates_match_independent_formulas():
    e = _errors(1, 4, 6)  # 24 values: the IQM is the mean of the middle 12
    agg = st.aggregate_errors({"ppo": e}, reps=50)["ppo"]
    assert set(agg) == {"iqm", "mean", "median"}
    middle = np.sort(e.ravel())[6:18]
    assert agg["iqm"].point == pytest.approx(middle.mean(), rel=1e-12)
    assert agg["iqm"].point == pytest.approx(scipy.stats.trim_mean(e.ravel(), 0.25), rel=1e-12)
    assert agg["mean"].point == pytest.approx(e.mean(), rel=1e-12)
    assert agg["median"].point == pytest.approx(np.median(e.mean(axis=0)), rel=1e-12)
    # the IQM is not the mean here (the data is skewed): the test can tell them apart
    assert abs(agg["iqm"].point - agg["mean"].point) > 1e-3


def test_iqm_of_three_runs_of_one_episode_is_the_plain_mean():
    # rliable (scipy.trim_mean) cuts int(0.25 n) whole values from each end: none for n = 3
    e = np.array([[0.1], [0.2], [0.9]])
    assert st.aggregate_errors({"a": e}, reps=20)["a"]["iqm"].point == pytest.approx(0.4)


def test_intervals_contain_the_point_and_shrink_with_more_data():
    small = st.aggregate_errors({"a": _errors(2, 3, 10)}, reps=REPS)["a"]
    large = st.aggregate_errors({"a": _errors(3, 10, 100)}, reps=REPS)["a"]
    for m in st.AGGREGATE_METRICS:
        for est in (small[m], large[m]):
            assert est.low <= est.point <= est.high
            assert est.low < est.high
        assert large[m].high - large[m].low < 0.6 * (small[m].high - small[m].low)


def test_one_run_gives_a_degenerate_interval():
    # resampling one run per episode always gives the data back
    e = _errors(4, 1, 8)
    agg = st.aggregate_errors({"a": e}, reps=30)["a"]
    for m in st.AGGREGATE_METRICS:
        assert agg[m].low == pytest.approx(agg[m].point) and agg[m].high == pytest.approx(agg[m].point)


def test_reproducible_for_a_seed_and_global_rng_untouched():
    data = {"ppo": _errors(5, 4, 12), "sac": _errors(6, 3, 12)}
    np.random.seed(1234)  # noqa: NPY002
    before = np.random.get_state()  # noqa: NPY002
    a = st.aggregate_errors(data, reps=REPS, seed=7)
    p = st.performance_profile(data, [0.2, 0.4], reps=50, seed=7)
    c = st.sample_efficiency({"ppo": _errors(8, 4, 5)}, np.arange(5.0), reps=50, seed=7)
    assert _same_state(before, np.random.get_state())  # noqa: NPY002
    assert st.aggregate_errors(data, reps=REPS, seed=7) == a
    other = st.aggregate_errors(data, reps=REPS, seed=8)
    assert other["ppo"]["iqm"].low != a["ppo"]["iqm"].low
    # an algorithm's interval does not depend on the other algorithms in the mapping
    assert st.aggregate_errors({"sac": data["sac"]}, reps=REPS, seed=7)["sac"] == a["sac"]
    assert np.array_equal(st.performance_profile(data, [0.2, 0.4], reps=50, seed=7)["sac"].low, p["sac"].low)
    c2 = st.sample_efficiency({"ppo": _errors(8, 4, 5)}, np.arange(5.0), reps=50, seed=7)
    assert np.array_equal(c2["ppo"].low, c["ppo"].low)


def _exact_quantiles(values: list[float], q: float, slack: float) -> tuple[float, float]:
    v = np.sort(values)
    return float(np.quantile(v, max(q - slack, 0), method="lower")), float(
        np.quantile(v, min(q + slack, 1), method="higher")
    )


def test_stratified_bootstrap_against_every_resample():
    # 3 runs x 2 episodes; the columns are correlated, so resampling whole runs (rows) would
    # give a wider distribution than rliable's per-episode resampling
    e = np.array([[0.0, 0.1], [1.0, 1.3], [3.0, 2.6]])
    draws = list(itertools.product(range(3), repeat=3))  # the 27 ordered draws of 3 runs
    means, iqms = [], []
    for i0, i1 in itertools.product(draws, draws):  # independently for each episode: 729
        sample = np.concatenate([e[list(i0), 0], e[list(i1), 1]])
        means.append(sample.mean())
        iqms.append(np.sort(sample)[1:5].mean())  # n = 6: one value cut from each end
    results = {}
    for confidence in (0.5, 0.9):
        agg = results[confidence] = st.aggregate_errors({"a": e}, reps=2500, confidence=confidence)["a"]
        lo_q, hi_q = (1 - confidence) / 2, (1 + confidence) / 2
        for name, dist in (("mean", means), ("iqm", iqms)):
            lo_a, lo_b = _exact_quantiles(dist, lo_q, 0.03)
            hi_a, hi_b = _exact_quantiles(dist, hi_q, 0.03)
            assert lo_a <= agg[name].low <= lo_b, (name, confidence)
            assert hi_a <= agg[name].high <= hi_b, (name, confidence)
    # the row (whole-run) bootstrap's 90 % interval of the mean is wider: the test can tell
    rows = [e[list(i)].mean() for i in draws]
    assert np.quantile(rows, 0.05) < results[0.9]["mean"].low - 0.05


# ----------------------------------------------------------------------------- profiles


def test_performance_profile_counts_ties_at_the_threshold():
    e = np.array([[0.1, 0.2, 0.2], [0.3, 0.2, 0.5]])
    taus = np.array([0.0, 0.1, 0.2, 0.25, 0.3, 0.5, 0.6])
    prof = st.performance_profile({"a": e}, taus, reps=REPS)["a"]
    expected = [0, 1 / 6, 4 / 6, 4 / 6, 5 / 6, 1, 1]  # counted by hand: error <= tau
    np.testing.assert_allclose(prof.fraction, expected, atol=1e-12)
    np.testing.assert_array_equal(prof.thresholds, taus)
    with pytest.raises(ValueError, match="read-only"):
        prof.fraction[0] = 1.0
    assert np.all(prof.low <= prof.fraction + 1e-12) and np.all(prof.fraction <= prof.high + 1e-12)


def test_performance_profile_matches_a_direct_count_and_is_non_decreasing():
    e = np.round(_errors(9, 4, 25), 2)  # rounded: many ties with the thresholds
    taus = np.round(np.linspace(0, 1.2, 61), 2)
    prof = st.performance_profile({"ppo": e}, taus, reps=REPS)["ppo"]
    direct = [np.count_nonzero(e <= t) / e.size for t in taus]
    np.testing.assert_allclose(prof.fraction, direct, atol=1e-12)
    for arr in (prof.fraction, prof.low, prof.high):
        assert np.all(np.diff(arr) >= -1e-12)
        assert np.all((arr >= 0) & (arr <= 1))
    assert np.all(prof.low <= prof.fraction + 1e-12) and np.all(prof.fraction <= prof.high + 1e-12)
    assert np.any(prof.high > prof.low)


# ----------------------------------------------------------------------------- curves


def test_sample_efficiency_on_monotone_curves():
    x = np.array([0.0, 1e4, 2e4, 4e4, 8e4])
    c = np.array([0.5, 0.8, 1.0, 1.3])  # 4 runs: the IQM is the mean of the middle two
    curves = c[:, None] / (1.0 + x[None, :] / 1e4)
    res = st.sample_efficiency({"ppo": curves, "same": np.tile(curves[1], (4, 1))}, x, reps=REPS)
    ppo = res["ppo"]
    np.testing.assert_array_equal(ppo.x, x)
    np.testing.assert_allclose(ppo.iqm, 0.9 / (1.0 + x / 1e4), rtol=1e-12)
    assert np.all(np.diff(ppo.iqm) < 0)
    assert np.all(ppo.low <= ppo.iqm + 1e-12) and np.all(ppo.iqm <= ppo.high + 1e-12)
    assert np.all(ppo.high > ppo.low)
    # identical runs: no uncertainty
    np.testing.assert_allclose(res["same"].low, res["same"].iqm)
    np.testing.assert_allclose(res["same"].high, res["same"].iqm)


def test_sample_efficiency_iqm_equals_rliable_per_point():
    from rliable import metrics

    e = _errors(10, 5, 7)
    res = st.sample_efficiency({"a": e}, np.arange(7.0), reps=20)["a"]
    np.testing.assert_allclose(res.iqm, [metrics.aggregate_iqm(e[:, j]) for j in range(7)], rtol=1e-12)
    # 5 runs: int(1.25) = 1 value cut from each end
    np.testing.assert_allclose(res.iqm, np.sort(e, axis=0)[1:4].mean(axis=0), rtol=1e-12)


def test_sample_efficiency_per_episode_curves_pool_runs_and_episodes():
    rng = np.random.default_rng(14)
    e = rng.gamma(2.0, 0.2, size=(4, 3, 5))  # 4 runs x 3 episodes x 5 points
    res = st.sample_efficiency({"a": e}, np.arange(5.0), reps=200)["a"]
    # 12 (run, episode) values per point: the mean of the middle 6
    expected = [np.sort(e[..., j].ravel())[3:9].mean() for j in range(5)]
    np.testing.assert_allclose(res.iqm, expected, rtol=1e-12)
    assert np.all(res.low <= res.iqm + 1e-12) and np.all(res.iqm <= res.high + 1e-12)
    # the same point estimate and interval as aggregate_errors on each point's matrix
    for j in (0, 4):
        agg = st.aggregate_errors({"a": e[..., j]}, reps=200)["a"]["iqm"]
        assert agg.point == pytest.approx(res.iqm[j], rel=1e-12)
    with pytest.raises(ValueError, match=r"curves\['a'\].*\(1, 1, 1, 2\)"):
        st.sample_efficiency({"a": np.ones((1, 1, 1, 2))}, [0.0, 1.0])


def test_resample_curve_hand_cases():
    xr, yr = [10.0, 20.0, 40.0], [0.9, 0.5, 0.7]
    grid = [0.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0]
    nan = np.nan
    np.testing.assert_allclose(st.resample_curve(xr, yr, grid), [nan, 0.9, 0.9, 0.5, 0.5, 0.7, 0.7])
    np.testing.assert_allclose(
        st.resample_curve(xr, yr, grid, mode="best"), [nan, 0.9, 0.9, 0.5, 0.5, 0.5, 0.5]
    )
    np.testing.assert_allclose(
        st.resample_curve(xr, yr, grid, mode="linear"), [nan, 0.9, 0.7, 0.5, 0.6, 0.7, 0.7]
    )


def test_first_crossing_hand_cases():
    x, y = [1.0, 2.0, 3.0, 4.0], [0.9, 0.6, 0.4, 0.3]
    assert st.first_crossing(x, y, 0.6) == 2.0  # exactly at a point counts
    assert st.first_crossing(x, y, 0.5) == 3.0  # no interpolation: the next point
    assert st.first_crossing(x, y, 1.0) == 1.0
    assert st.first_crossing(x, y, 0.1) is None
    assert st.first_crossing([1.0, 2.0], [np.nan, 0.2], 0.5) == 2.0


# ----------------------------------------------------------------------------- JSON, plots


def test_results_become_plain_json_with_the_project_converter():
    import json

    from vibrobot_env.files import json_safe

    data = {"a": _errors(11, 3, 4)}
    out = {
        "agg": st.aggregate_errors(data, reps=20),
        "prof": st.performance_profile(data, [0.1, 0.5], reps=20),
        "curve": st.sample_efficiency(data, [1.0, 2.0, 3.0, 4.0], reps=20),
        "extra": [np.float64(np.nan), np.int64(3), np.arange(2), None, "x"],
    }
    plain = json_safe(out)
    assert json.loads(json.dumps(plain, allow_nan=False)) == plain
    assert set(plain["agg"]["a"]["iqm"]) == {"point", "low", "high"}
    assert plain["prof"]["a"]["thresholds"] == [0.1, 0.5]
    assert set(plain["curve"]["a"]) == {"x", "iqm", "low", "high"}
    assert plain["extra"] == [None, 3, [0, 1], None, "x"]


def test_plots_write_png_and_leave_matplotlib_alone(tmp_path):
    import matplotlib
    import matplotlib.pyplot as plt

    data = {"PPO": _errors(12, 3, 10), "SAC": _errors(13, 4, 10, scale=0.7)}
    agg = st.aggregate_errors(data, reps=30)
    prof = st.performance_profile(data, np.linspace(0, 1, 11), reps=30)
    x = np.arange(6.0) * 1e4
    curves = st.sample_efficiency(
        {k: np.sort(v[:, :6], axis=1)[:, ::-1] for k, v in data.items()}, x, reps=30
    )
    backend, rc = matplotlib.get_backend(), dict(matplotlib.rcParams)
    open_before = plt.get_fignums()
    paths = [
        st.plot_interval_estimates(agg, tmp_path / "iqm.png"),
        st.plot_performance_profiles(prof, tmp_path / "sub" / "profiles.png", xlabel="tau"),
        st.plot_sample_efficiency(curves, tmp_path / "curves.png", reference={"averaged": 0.3}),
    ]
    for p in paths:
        assert p.exists() and p.stat().st_size > 1000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plt.get_fignums() == open_before
    assert matplotlib.get_backend() == backend and dict(matplotlib.rcParams) == rc


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("errors", "match"),
    [
        ({"ppo": np.ones(5)}, r"errors\['ppo'\].*\(5,\)"),
        ({"ppo": np.ones((0, 5))}, r"errors\['ppo'\].*\(0, 5\)"),
        ({"ppo": np.ones((2, 3, 4))}, r"errors\['ppo'\].*\(2, 3, 4\)"),
        ({"ok": np.ones((2, 2)), "sac": np.array([[0.1, np.nan]])}, r"errors\['sac'\].*nan.*\(0, 1\)"),
        ({"ppo": [["a", "b"]]}, r"errors\['ppo'\]"),
        ({}, "non-empty"),
    ],
)
def test_bad_errors_are_named(errors, match):
    with pytest.raises(ValueError, match=match):
        st.aggregate_errors(errors, reps=10)
    with pytest.raises(ValueError, match=match):
        st.performance_profile(errors, [0.1], reps=10)


def test_bad_options_and_vectors_are_named():
    e = {"a": np.ones((2, 3))}
    with pytest.raises(ValueError, match="reps .* 0"):
        st.aggregate_errors(e, reps=0)
    with pytest.raises(ValueError, match=r"confidence .* 1\.5"):
        st.aggregate_errors(e, confidence=1.5)
    with pytest.raises(ValueError, match="seed .* -1"):
        st.aggregate_errors(e, seed=-1)
    with pytest.raises(ValueError, match=r"thresholds .* \(1, 2\)"):
        st.performance_profile(e, [[0.1, 0.2]])
    with pytest.raises(ValueError, match=r"curves\['a'\] has 3 points .* x has 2"):
        st.sample_efficiency(e, [0.0, 1.0])
    with pytest.raises(ValueError, match="x must be strictly increasing"):
        st.sample_efficiency(e, [0.0, 2.0, 1.0])
    with pytest.raises(ValueError, match="mode .* 'nearest'"):
        st.resample_curve([1.0, 2.0], [0.1, 0.2], [1.5], mode="nearest")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="y_run has 1 values, x_run has 2"):
        st.resample_curve([1.0, 2.0], [0.1], [1.5])
    with pytest.raises(ValueError, match="x_run must be strictly increasing"):
        st.resample_curve([2.0, 2.0], [0.1, 0.2], [1.5])
    with pytest.raises(ValueError, match=r"y must have the shape of x \(2,\)"):
        st.first_crossing([1.0, 2.0], [0.1], 0.5)
    with pytest.raises(ValueError, match="level .* nan"):
        st.first_crossing([1.0, 2.0], [0.1, 0.2], float("nan"))
    with pytest.raises(ValueError, match=r"aggregates\['a'\] lacks \['mean', 'median'\]"):
        st.plot_interval_estimates({"a": {"iqm": st.IntervalEstimate(1, 0, 2)}}, "unused.png")


def test_import_is_light():
    code = (
        "import sys, agents.evaluation, agents.benchmarking.statistics\n"
        "heavy = [m for m in ('rliable', 'matplotlib', 'torch', 'stable_baselines3', 'ray', 'arch')"
        " if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
