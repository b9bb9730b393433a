"""The benchmark's intervals, paired comparisons, perturbation replicates and new scenario
families (issue 19).

References: rliable's ``StratifiedBootstrap`` for the bootstrap draws, brute-force bootstrap
distributions of tiny samples, closed-form Clopper-Pearson bounds, the configs' boxes, and
direct rollouts of the same episodes.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from agents.benchmarking import benchmark as bench
from agents.benchmarking.benchmark import (
    compare_results,
    replicate_episodes,
    resolvable_tolerance,
    run_benchmark,
)
from agents.benchmarking.statistics import stratified_mean_interval
from agents.benchmarking.suite import Group, Suite, full_suite, load_suite
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import rollout
from agents.evaluation.scenarios import RAMP_HOLD, RAMP_STEPS, SINE_PERIODS, ramp_episodes, sine_episodes
from vibrobot_env.files import CONFIGS_PACKAGE, packaged_file, read_yaml

V_RANGE = (-2.5, 2.8)


def test_bootstrap_draws_are_rliables_stratified_bootstrap():
    """The resamples are those of rliable's StratifiedBootstrap for the same seeds."""
    rliable = pytest.importorskip("rliable.library")
    rng = np.random.default_rng(3)
    groups = [rng.normal(size=24), rng.normal(size=48), rng.normal(size=5)]
    per_group, overall = stratified_mean_interval(groups, reps=400, seed=11)
    draws = []
    for g, v in enumerate(groups):
        np.random.seed(11 + g)  # noqa: NPY002 -- rliable draws from the global RandomState
        boot = rliable.StratifiedBootstrap(v[:, None])
        means = np.asarray(boot.apply(lambda x: np.array([np.mean(x)]), 400))[:, 0]
        draws.append(means)
        lo, hi = np.percentile(means, [2.5, 97.5])
        # the same resamples (other ones would move the bounds by ~1e-2); the means agree to
        # the rounding of numpy's summation order
        assert (per_group[g].low, per_group[g].high) == pytest.approx((lo, hi), rel=1e-12, abs=1e-15)
        assert per_group[g].point == np.mean(v)
    lo, hi = np.percentile(np.mean(draws, axis=0), [2.5, 97.5])
    assert (overall.low, overall.high) == pytest.approx((lo, hi), rel=1e-12, abs=1e-15)
    assert overall.point == pytest.approx(np.mean([np.mean(v) for v in groups]))


def test_bootstrap_of_two_values_brute_force():
    """Two values a < b: a resample's mean is a, (a+b)/2 or b with probabilities 1/4, 1/2,
    1/4, so the 95 % percentile interval is [a, b]; a constant sample has a zero-width one."""
    (g,), overall = stratified_mean_interval([np.array([1.0, 3.0])], reps=4000, seed=0)
    assert (g.low, g.high) == (1.0, 3.0) and g.point == 2.0
    (c,), _ = stratified_mean_interval([np.full(7, 0.25)], reps=100)
    assert (c.low, c.point, c.high) == (0.25, 0.25, 0.25)
    # the global numpy stream is left where it was
    np.random.seed(5)  # noqa: NPY002
    before = np.random.random()  # noqa: NPY002
    np.random.seed(5)  # noqa: NPY002
    stratified_mean_interval([np.arange(6.0)], reps=50)
    assert np.random.random() == before  # noqa: NPY002


def test_bootstrap_refuses_bad_input():
    with pytest.raises(ValueError, match="non-finite"):
        stratified_mean_interval([np.array([1.0, np.nan])])
    with pytest.raises(ValueError, match="reps"):
        stratified_mean_interval([np.ones(3)], reps=0)
    with pytest.raises(ValueError, match="at least one group"):
        stratified_mean_interval([])


def test_ramps_and_sines_are_what_their_docstrings_say():
    ramps = ramp_episodes(6, 7, V_RANGE, 200)
    for j, ep in enumerate(ramps):
        r = np.asarray(ep.schedule)
        d = RAMP_STEPS[j % len(RAMP_STEPS)]
        assert r.shape == (200,) and np.all((r >= V_RANGE[0]) & (r <= V_RANGE[1]))
        assert np.all(r[:RAMP_HOLD] == r[0]) and np.all(r[RAMP_HOLD + d :] == r[-1])
        slope = np.diff(r[RAMP_HOLD - 1 : RAMP_HOLD + d])
        assert np.allclose(slope, (r[-1] - r[0]) / d)  # a straight ramp over d steps
        assert abs(r[-1] - r[0]) >= 0.3 * (V_RANGE[1] - V_RANGE[0])
        assert ep.seed == 7 + j
    sines = sine_episodes(6, 8, V_RANGE, 200)
    for j, ep in enumerate(sines):
        r = np.asarray(ep.schedule)
        period = SINE_PERIODS[j % len(SINE_PERIODS)]
        assert np.all((r >= V_RANGE[0] - 1e-12) & (r <= V_RANGE[1] + 1e-12))
        assert np.allclose(r[period:], r[:-period])  # periodic with its period
        assert not np.allclose(r[period // 2 :], r[: -(period // 2)])
        assert np.all(np.diff(r) != 0)  # it never holds still
    # seeded: the same schedules again
    assert [e.schedule for e in sine_episodes(6, 8, V_RANGE, 200)] == [e.schedule for e in sines]
    with pytest.raises(ValueError, match="ramp"):
        ramp_episodes(2, 0, V_RANGE, 100, ramp_steps=(100,))


def test_ood_group_plants_lie_outside_the_randomisation_box():
    from vibrobot_env.envs import VibroBotEngine

    box = read_yaml(packaged_file(CONFIGS_PACKAGE, "env", "domain_randomized.yaml"), "c")["env"]
    suite = full_suite()
    (ood,) = [g for g in suite.groups if g.name == "steps_ood"]
    engine = VibroBotEngine(1, ood.config)
    for ep in ood.episodes((-2.0, 2.0), suite.seed_base):
        engine.reset_one(0, seed=ep.seed, options=ep.options())
        p = engine.episode_params[0]
        for key, (lo, hi) in box["domain_randomization"].items():
            assert not lo <= getattr(p, key) <= hi, (key, getattr(p, key))


def test_steady_state_metrics_skip_targets_that_never_hold():
    """A sinusoid has no steady segment: its steady-state metrics are undefined (None per
    group, left out of overall); a ramp's are measured on its holds."""
    suite = Suite(
        "t",
        [
            Group("sines", kind="sine", n_episodes=2, steps=60),
            Group("ramps", kind="ramp", n_episodes=1, steps=140),
        ],
    )
    from agents.controllers import ConstantPolicy

    data, rollouts = run_benchmark({"constant": ConstantPolicy()}, suite)
    res = data["results"]["constant"]
    assert res["sines"]["steady_state_error"] is None and res["sines"]["settling_time"] is None
    ro = rollouts["constant"]["ramps"]
    err = np.abs(ro.velocity - ro.target)[0] / ro.v_top
    window = suite.steady_window
    # two holds (before and after the ramp), each scored on its last window steps
    expected = np.mean([err[RAMP_HOLD - window : RAMP_HOLD].mean(), err[-window:].mean()])
    assert res["ramps"]["steady_state_error"] == pytest.approx(expected)
    assert res["overall"]["steady_state_error"] == res["ramps"]["steady_state_error"]


def _tiny_suite() -> Suite:
    return Suite(
        "tiny",
        [
            Group("steps", kind="steps", n_episodes=3, steps=40, n_changes=1),
            Group(
                "steps_dr",
                kind="steps",
                n_episodes=3,
                steps=40,
                n_changes=1,
                seed_offset=3000,
                env_overrides=load_suite("default").groups[3].env_overrides,
            ),
        ],
    )


def test_replicates_perturb_only_what_they_say(monkeypatch):
    """Replicate k of an episode keeps its targets and plant; with a zero perturbation on a
    noise-free plant it is replicate 0 exactly, so nothing else differs."""
    from agents.controllers import FeedbackController
    from vibrobot_env.envs import VibroBotEngine

    suite = _tiny_suite()
    policy = FeedbackController.from_env(VibroBotEngine(1, None))
    for group in suite.groups:
        eps = group.episodes(V_RANGE, suite.seed_base)
        ro0 = rollout(policy, eps, group.config, steps=group.steps)
        reps = replicate_episodes(eps, ro0.params, group, 1)
        assert [e.schedule for e in reps] == [e.schedule for e in eps]
        assert [e.params for e in reps] == ro0.params
        assert len({e.seed for e in reps} | {e.seed for e in eps}) == 2 * len(eps)
        for e in reps:
            x1, x2 = e.state[:2]
            assert 0.5 * bench.PERTURBATION <= abs(x2 - x1) <= bench.PERTURBATION and x1 == -x2
    monkeypatch.setattr(bench, "PERTURBATION", 0.0)
    group = suite.groups[0]
    eps = group.episodes(V_RANGE, suite.seed_base)
    ro0 = rollout(policy, eps, group.config, steps=group.steps)
    ro1 = rollout(policy, replicate_episodes(eps, ro0.params, group, 1), group.config, steps=group.steps)
    assert np.array_equal(ro0.velocity, ro1.velocity)


def test_replicate_spread_and_comparisons_brute_force():
    """The standard error, paired comparisons and collision rate of a run, recomputed here
    from the per-replicate rollouts by their definitions."""
    from scipy.stats import beta

    from agents.controllers import AveragedModelController, FeedbackController
    from vibrobot_env.envs import VibroBotEngine

    suite = _tiny_suite()
    core = VibroBotEngine(1, None)
    policies = {
        "feedback": FeedbackController.from_env(core),
        "averaged": AveragedModelController.from_env(core),
    }
    data, _ = run_benchmark(policies, suite, replicates=3)
    v_range = tuple(data["suite"]["v_range"])
    for name, policy in policies.items():
        ses = []
        for group in suite.groups:
            eps = group.episodes(v_range, suite.seed_base)
            ro0 = rollout(policy, eps, group.config, steps=group.steps)
            errors = [tracking_metrics(ro0)["mean_abs_error"]]
            for k in (1, 2):
                ro = rollout(
                    policy, replicate_episodes(eps, ro0.params, group, k), group.config, steps=group.steps
                )
                errors.append(tracking_metrics(ro)["mean_abs_error"])
            errors = np.array(errors)
            block = data["statistics"][name]["replicates"][group.name]
            assert block["mean_abs_error"] == pytest.approx(errors.mean(axis=1).tolist())
            se = np.sqrt(
                np.mean([np.var(errors[:, j], ddof=1) for j in range(errors.shape[1])]) / errors.shape[1]
            )
            assert block["standard_error"] == pytest.approx(se)
            ses.append(se)
        overall = data["statistics"][name]["replicates"]["overall"]["standard_error"]
        assert overall == pytest.approx(np.sqrt(ses[0] ** 2 + ses[1] ** 2) / 2)
        assert resolvable_tolerance(data, name) == pytest.approx(bench.TOLERANCE_SIGMAS * overall)
        # no collisions in 2 groups x 3 episodes x 3 replicates: Clopper-Pearson [0, 1 - 0.025^(1/18)]
        rate = data["statistics"][name]["collision_rate"]
        assert rate["episodes"] == 18 and rate["collisions"] == 0 and rate["per_1000"] == 0.0
        assert rate["ci"][0] == 0.0
        assert rate["ci"][1] == pytest.approx(1000 * (1 - 0.025 ** (1 / 18)))
        assert rate["ci"][1] == pytest.approx(1000 * beta.ppf(0.975, 1, 18))
    # a policy against itself: a tie at exactly 0; the paired difference is the difference
    # of the per-episode errors
    same = data["comparisons"]["feedback"]["feedback"]["overall"]
    assert same == {"difference": 0.0, "ci": [0.0, 0.0], "verdict": "tie"}
    d = data["comparisons"]["averaged"]["feedback"]
    for group in suite.groups:
        a = np.array(data["episodes"]["averaged"][group.name]["mean_abs_error"])
        f = np.array(data["episodes"]["feedback"][group.name]["mean_abs_error"])
        assert d[group.name]["difference"] == pytest.approx(np.mean(a - f))
        lo, hi = d[group.name]["ci"]
        assert lo <= d[group.name]["difference"] <= hi
        assert d[group.name]["verdict"] == ("higher" if lo > 0 else "lower" if hi < 0 else "tie")


def test_compare_results_bit_exact_and_tolerant_rows():
    from agents.controllers import FeedbackController
    from vibrobot_env.envs import VibroBotEngine

    suite = _tiny_suite()
    data, _ = run_benchmark(
        {"feedback": FeedbackController.from_env(VibroBotEngine(1, None))}, suite, replicates=2
    )
    assert compare_results(data, data) == []
    other = copy.deepcopy(data)
    other["results"]["feedback"]["overall"]["mean_abs_error"] += 1e-15
    assert compare_results(other, data)  # a bit-exact row refuses the smallest change
    assert compare_results(other, data, tolerant=("feedback",)) == []
    tol = resolvable_tolerance(data, "feedback")
    assert tol > 0
    other["results"]["feedback"]["overall"]["mean_abs_error"] += 1.5 * tol
    assert compare_results(other, data, tolerant=("feedback",))
    other = copy.deepcopy(data)
    other["results"]["feedback"]["steps"]["collisions"] = 3
    assert any("collisions" in p for p in compare_results(other, data, tolerant=("feedback",)))


def test_replicates_must_be_a_positive_integer():
    from agents.controllers import ConstantPolicy

    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="replicates"):
            run_benchmark({"constant": ConstantPolicy()}, _tiny_suite(), replicates=bad)


def test_replicates_leave_the_suite_run_as_it_was():
    """Replicate 0 is the suite as it is, also for a policy that draws from one generator
    across rollouts (RandomPolicy): its numbers do not depend on the number of replicates."""
    from agents.controllers import RandomPolicy

    suite = _tiny_suite()
    one, _ = run_benchmark({"random": RandomPolicy(3)}, suite, replicates=1)
    three, _ = run_benchmark({"random": RandomPolicy(3)}, suite, replicates=3)
    assert one["results"] == three["results"] and one["episodes"] == three["episodes"]
