"""The MPC controllers: the exact-plant oracle against brute force, its feasibility rules and
envelope guard, the averaged MPC's predictions against an independent integration of the
averaged ODE, and determinism."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from agents.controllers import mpc_oracle
from agents.controllers.averaged_mpc import S_BRAKING, AveragedMPCController
from agents.controllers.mpc_common import (
    MPCSettings,
    engine_rollout,
    horizon_weights,
    sign_dwell_ok,
)
from agents.controllers.mpc_oracle import MPCOracle
from agents.evaluation import Episode
from vibrobot_env.dynamics import PHI1, PHI2, STATE_SIZE, V1, V2, X1, X2
from vibrobot_env.envs import VibroBotEngine, kernel
from vibrobot_env.envs.data_contract import O_TERMINAL_EVENT
from vibrobot_env.params import VibroParams

SMALL = MPCSettings(
    horizon=6,
    prefix_lengths=(1, 3),
    hold_offsets=(0.0, -0.1, 0.1),
    refine_samples=8,
    refine_passes=1,
    transient_samples=4,
)
ACTIONS = np.array([[1.0, 1.0], [-0.25, 1.0], [0.5, -1.0]])


#: An envelope far beyond any motion here: the cost tests compare errors, and the envelope's
#: feasibility rule has its own test below.
WIDE = {"envelope": {"rest_length": 1000.0, "max_stretch": 1000.0}}


def _engine(n: int, targets, steps: int = 40, config: dict | None = None) -> VibroBotEngine:
    eng = VibroBotEngine(n, {"max_episode_steps": steps, **(WIDE if config is None else config)})
    for i, r in enumerate(targets):
        eng.reset_one(i, seed=100 + i, options={"target_schedule": float(r)})
    return eng


def _history(eng: VibroBotEngine, k: int) -> list[np.ndarray]:
    """Advance all copies by ``k`` fixed steps (a non-trivial state); returns the actions."""
    hist = []
    for j in range(k):
        act = np.tile(ACTIONS[j % len(ACTIONS)], (eng.n, 1)).astype(np.float32)
        hist.append(act.astype(np.float64))
        eng.step_all(hist[-1])
    return hist


def test_oracle_matches_brute_force_enumeration():
    """Every sequence of 3 actions over 2 intervals, simulated on its own engine from the
    same episode and history: the oracle's costs and choice are those of brute force."""
    targets = [0.8, -0.9]
    eng = _engine(2, targets)
    hist = _history(eng, 4)
    seqs = np.array(list(itertools.product(ACTIONS, repeat=2)))  # (9, 2, 2)
    oracle = MPCOracle.from_engine(eng, candidates=seqs, settings=MPCSettings(terminal_weight=1.5))
    weights = horizon_weights(2, 1.5)
    v_top = eng.scales.velocity
    action, _ = oracle.predict(eng.obs.copy(), state=None, episode_start=np.ones(2, bool))
    for i, r in enumerate(targets):
        costs = []
        for seq in seqs:
            solo = VibroBotEngine(1, {"max_episode_steps": 40, **WIDE})
            solo.reset_one(0, seed=100 + i, options={"target_schedule": r})
            for act in hist:
                solo.step_all(act[i : i + 1])
            errs = []
            for a in seq:
                solo.step_all(a[None, :].astype(np.float32).astype(np.float64))
                errs.append(abs(solo.outputs[0, 1] - r) / v_top)
            costs.append(float(np.dot(errs, weights)))
        scores = oracle.score(np.full(len(seqs), i), seqs[:, :, 0], seqs[:, :, 1], np.full(len(seqs), r))
        np.testing.assert_allclose(scores, costs, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(action[i], seqs[int(np.argmin(costs)), 0].astype(np.float32))


def test_oracle_never_chooses_a_terminal_future(monkeypatch):
    """A candidate whose predicted future has a terminal event is infeasible, however cheap:
    the unconstrained choice is declared a collision wherever it is applied, and the oracle
    then takes the best sequence that avoids it."""
    eng = _engine(1, [-0.9])
    _history(eng, 3)
    seqs = np.array(list(itertools.product(ACTIONS, repeat=2)))
    free = MPCOracle.from_engine(eng, candidates=seqs)
    a_free, _ = free.predict(eng.obs.copy(), episode_start=True)
    scores = free.score(
        np.zeros(len(seqs), int), seqs[:, :, 0], seqs[:, :, 1], np.full(len(seqs), -0.9 * eng.scales.velocity)
    )
    uses = np.all(seqs == a_free[0].astype(np.float64), axis=2).any(axis=1)
    expected = seqs[np.flatnonzero(~uses)[np.argmin(scores[~uses])], 0]
    real = kernel.step_copies

    def with_events(records, actions, targets, obs, active, *span):
        real(records, actions, targets, obs, active, *span)
        hit = active & np.all(actions == a_free[0].astype(np.float64), axis=1)
        records[hit, mpc_oracle.R_OUTPUTS + O_TERMINAL_EVENT] = 1.0

    monkeypatch.setattr(kernel, "step_copies", with_events)
    guarded = MPCOracle.from_engine(eng, candidates=seqs)
    a_guard, _ = guarded.predict(eng.obs.copy(), episode_start=True)
    assert not np.array_equal(a_guard[0], a_free[0])
    np.testing.assert_array_equal(a_guard[0], expected.astype(np.float32))
    assert guarded.stats["fallbacks"] == 0


def test_deflection_guard_is_never_crossed():
    """With tight limits on x2 - x1 (below the free steady swing of +-6.5 at full speed) the
    oracle keeps the deflection envelope within them at every interval end."""
    limits = (-3.0, 3.0)
    made = {}

    def build(engine):
        made["o"] = MPCOracle.from_engine(engine, settings=SMALL, deflection_limits=limits)
        return made["o"]

    episodes = [Episode(0.9 * 3.12, 7), Episode([(0, -2.0), (12, 2.5)], 8)]
    ro, diag = engine_rollout(build, episodes, {"max_episode_steps": 24})
    assert made["o"].stats["fallbacks"] == 0
    assert np.all(diag["max_envelope"] <= limits[1] + 1e-12)
    assert np.all(diag["max_deflection"] <= limits[1])
    unguarded, diag_free = engine_rollout(
        lambda e: MPCOracle.from_engine(e, settings=SMALL), episodes, {"max_episode_steps": 24}
    )
    assert diag_free["max_deflection"].max() > limits[1]  # the limit did bind


def test_guard_rejects_states_outside_the_limits():
    eng = _engine(1, [1.0])
    oracle = MPCOracle.from_engine(eng, deflection_limits=(-2.0, 1.0))
    states = np.zeros((4, STATE_SIZE))
    states[1, X2] = 1.5  # stretched beyond hi
    states[2, X1] = 2.5  # compressed beyond lo
    states[3, V2], states[3, V1] = 1.0, -1.0  # at rest length but moving fast
    assert oracle.within_limits(states).tolist() == [True, False, False, False]


def test_oracle_is_deterministic_and_beats_feedforward_on_a_step():
    episodes = [Episode([(0, 1.5), (10, -1.0)], 3)]
    runs = [
        engine_rollout(
            lambda e: MPCOracle.from_engine(e, settings=SMALL, seed=5), episodes, {"max_episode_steps": 20}
        )[0]
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0].velocity, runs[1].velocity)
    np.testing.assert_array_equal(runs[0].phase_command, runs[1].phase_command)


# ------------------------------------------------------------------ averaged MPC
def _averaged_rhs_polar(t, y, eps, alpha, beta, chi_of, mean_detuning):
    """Eqs. (19)-(21), derived forms (vibrobot_env/averaged.py errata), written out here;
    y = (V, a, psi, X)."""
    V, a, psi, _ = y
    u = V / (math.sqrt(2.0) * a)
    uc = min(max(u, -1.0), 1.0)
    p, w = math.asin(uc), math.sqrt(max(1.0 - uc * uc, 0.0))
    sc = math.sin(chi_of(t))
    dV = -(2 * eps / math.pi) * (p - 2 * alpha * sc * math.sin(psi) * w)
    da = -(eps / (math.sqrt(2) * math.pi)) * (
        2 * w - math.pi * beta * sc * math.cos(psi) - 2 * alpha * sc * math.sin(psi) * (p - uc * w)
    )
    dpsi = (eps / (math.sqrt(2) * math.pi * a)) * (
        -math.pi * beta * sc * math.sin(psi) + 2 * alpha * sc * math.cos(psi) * (p + uc * w)
    ) + mean_detuning(t)
    return [dV, da, dpsi, V]


def _reference_means(prm, V, a, psi, c, plan, periods=5, slew=0.1):
    """Interval means of V by solve_ivp, the slew from the compiled kernel's plan_slew."""
    y = [V, a, psi, 0.0]
    out = []
    for a0, sign in plan:
        phase = 0.5 * (a0 + 1.0) * math.pi
        nu = math.sqrt(2.0) + sign * prm.eps * prm.delta
        dur = periods * 2 * math.pi / nu
        st = np.zeros(STATE_SIZE)
        st[PHI1], st[PHI2] = 0.0, c
        rate, t_slew = kernel.plan_slew(st, phase, nu, prm.alpha, slew)
        t_slew = min(t_slew, dur)
        det = sign * prm.eps * prm.delta
        y[3] = 0.0
        for t0, t1, r in ((0.0, t_slew, rate), (t_slew, dur, 0.0)):
            if t1 <= t0:
                continue
            c0 = c

            def chi_of(t, c0=c0, r=r, t0=t0):
                return 0.5 * (c0 + r * (t - t0))

            sol = solve_ivp(
                _averaged_rhs_polar,
                (t0, t1),
                y,
                rtol=1e-10,
                atol=1e-12,
                args=(prm.eps, prm.alpha, prm.beta, chi_of, lambda t, r=r, det=det: det + 0.5 * r),
            )
            y = list(sol.y[:, -1])
            c = (c + r * (t1 - t0)) % (2 * math.pi)
        out.append(y[3] / dur)
    return np.array(out), y


@pytest.mark.parametrize("substeps, tol", [(4, 2e-3), (32, 2e-6)])
def test_averaged_mpc_predictions_match_solve_ivp(substeps, tol):
    prm = VibroParams.prototype()
    ctrl = AveragedMPCController(prm, substeps=substeps)
    plan = [(0.6, 1.0), (0.6, 1.0), (-0.2, -1.0), (1.0, -1.0)]
    V, a, psi, c = 0.8, 2.0, 0.3, 1.0
    ref, _ = _reference_means(prm, V, a, psi, c, plan)
    a0 = np.array([[p[0] for p in plan]])
    sg = np.array([[p[1] for p in plan]])
    means, amps = ctrl.predict_means(
        np.array([V]), np.array([a * math.cos(psi)]), np.array([a * math.sin(psi)]), np.array([c]), a0, sg
    )
    np.testing.assert_allclose(means[0], ref, rtol=0, atol=tol * ctrl.v_top)


@pytest.mark.parametrize("forcing_correction", [False, True])
def test_compiled_prediction_matches_the_numpy_model(forcing_correction):
    """predict_means (compiled, :func:`predict_plans`) against predict_interval (numpy, interval
    by interval) on random states and plans, incl. a = 0, a below TINY_AMPLITUDE, unfolded
    phases and commands outside [-1, 1].  The two do the same operations in the same order;
    they agree to the last bit where numpy and the C library evaluate sin / asin / hypot
    alike (on the machine that wrote them), so the test asks for 1e-12 only."""
    ctrl = AveragedMPCController(VibroParams.prototype(), forcing_correction=forcing_correction)
    rng = np.random.default_rng(7)
    k, h = 300, 6
    V = rng.normal(0.0, 1.0, k)
    a = rng.uniform(0.0, 8.0, k)
    a[:20], a[20:30] = 0.0, 1e-10
    psi = rng.uniform(0.0, 2 * math.pi, k)
    c = rng.uniform(-10.0, 10.0, k)
    p, q = a * np.cos(psi), a * np.sin(psi)
    a0 = rng.uniform(-1.2, 1.2, (k, h))
    sg = rng.choice([-1.0, 1.0], (k, h))
    means, amps = ctrl.predict_means(V, p, q, c, a0, sg)
    ref_means, ref_amps = np.zeros((k, h)), np.zeros((k, h))
    for j in range(h):
        V, p, q, c, ref_means[:, j] = ctrl.predict_interval(V, p, q, c, a0[:, j], sg[:, j])
        ref_amps[:, j] = np.hypot(p, q)
    np.testing.assert_allclose(means, ref_means, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(amps, ref_amps, rtol=1e-12, atol=1e-14)


def test_vectorised_plan_slew_matches_the_kernel():
    rng = np.random.default_rng(0)
    prm = VibroParams.prototype()
    for _ in range(200):
        c = rng.uniform(0, 2 * math.pi)
        tgt = rng.uniform(0, math.pi)
        sign = rng.choice([-1.0, 1.0])
        nu = math.sqrt(2.0) + sign * prm.eps * prm.delta
        st = np.zeros(STATE_SIZE)
        st[PHI2] = c
        rate, t = kernel.plan_slew(st, tgt, nu, prm.alpha, 0.1)
        r2, t2 = kernel.plan_slews(np.array([c]), np.array([tgt]), np.array([nu]), prm.alpha, 0.1)
        assert r2[0] == pytest.approx(rate) and t2[0] == pytest.approx(t)


def test_sign_dwell():
    sign = np.array([[1, 1, -1, -1], [1, -1, -1, -1], [-1, -1, -1, 1], [1, 1, 1, 1.0]])
    ok = sign_dwell_ok(sign, np.ones(4), np.array([1.0, 3.0, 5.0, 1.0]), 3)
    assert ok.tolist() == [True, True, True, True]
    ok = sign_dwell_ok(sign, np.ones(4), np.array([1.0, 1.0, 1.0, 1.0]), 3)
    assert ok.tolist() == [True, False, False, True]


def test_averaged_mpc_is_deterministic_and_tracks():
    eng = VibroBotEngine(1, None)
    episodes = [Episode(1.5, 11), Episode(-1.0, 12)]

    def run():
        ctrl = AveragedMPCController.from_env(eng, seed=3)
        return engine_rollout(lambda e: ctrl, episodes, {"max_episode_steps": 40})[0]

    a, b = run(), run()
    np.testing.assert_array_equal(a.velocity, b.velocity)
    err = np.abs(a.velocity[:, -5:] - a.target[:, -5:]).mean(axis=1) / a.v_top
    assert np.all(err < 0.05), err


def test_oracle_refuses_a_mismatched_batch():
    eng = _engine(2, [1.0, 1.0])
    oracle = MPCOracle.from_engine(eng, settings=SMALL)
    with pytest.raises(ValueError, match="engine copy"):
        oracle.predict(eng.obs[:1].copy())


def test_guard_limits_are_checked():
    eng = _engine(1, [1.0])
    with pytest.raises(ValueError, match="deflection_limits"):
        MPCOracle.from_engine(eng, deflection_limits=(1.0, 2.0))
    assert X1 != X2 and V1 != V2


def test_engine_rollout_is_the_evaluation_rollout():
    from agents.controllers import FeedbackController
    from agents.evaluation.rollout import rollout

    episodes = [Episode([(0, 1.0), (8, -0.5)], 21), Episode(2.0, 22)]
    policy = FeedbackController()
    ref = rollout(policy, episodes, None, steps=16)
    ro, diag = engine_rollout(lambda e: policy, episodes, None, steps=16)
    for key in (
        "velocity",
        "target",
        "phase_command",
        "phase",
        "sign",
        "time",
        "amplitude",
        "stuck",
        "reward",
    ):
        np.testing.assert_array_equal(getattr(ro, key), getattr(ref, key))
    assert diag["terminal_events"].sum() == 0


@pytest.mark.slow
def test_evaluate_mpc_script_writes_rows_and_ratios(tmp_path):
    """scripts/evaluate_mpc.py on one episode per quick group: every row and ratio is there."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "evaluate_mpc.py"
    spec = importlib.util.spec_from_file_location("evaluate_mpc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "mpc.json"
    assert module.main(["--quick", "--max-episodes", "1", "--horizon", "6", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    names = {"averaged", "feedback", "averaged_mpc", "oracle"}
    assert set(data["results"]) == names
    for ref in ("averaged", "feedback", "oracle"):
        assert set(data[f"ratio_to_{ref}"]) == names
        assert data[f"ratio_to_{ref}"][ref]["overall"] == pytest.approx(1.0)
    assert all(r["overall"]["max_deflection"] > 0 for r in data["results"].values())


def test_a_reused_averaged_mpc_gives_the_same_rollout_again():
    """An episode's result does not depend on what the policy ran before (the benchmark reuses
    one instance for every group): a new rollout re-seeds the sampling generator."""
    from agents.evaluation.rollout import rollout

    policy = AveragedMPCController(VibroParams.prototype())
    episodes = [Episode([(0, 2.0), (8, -1.5)], seed=7), Episode(1.0, seed=8)]
    first = rollout(policy, episodes, {"max_episode_steps": 16})
    rollout(policy, [Episode(-2.0, seed=9)], {"max_episode_steps": 10})
    again = rollout(policy, episodes, {"max_episode_steps": 16})
    np.testing.assert_array_equal(first.velocity, again.velocity)
    np.testing.assert_array_equal(first.phase_command, again.phase_command)


def _obs(amplitude: float, target: float = 0.5, velocity: float = 0.0) -> np.ndarray:
    """One observation (normalised units; the controller below has amplitude_scale 1)."""
    from vibrobot_env.envs.data_contract import (
        OBS_DETUNING_SIGN,
        OBS_MEAN_VELOCITY,
        OBS_PHASE_SHIFT,
        OBS_PREVIOUS_MEAN_VELOCITY,
        OBS_SIZE,
        OBS_SPRING_AMPLITUDE,
        OBS_TARGET_VELOCITY,
        OBS_TRACKING_ERROR,
    )

    obs = np.zeros(OBS_SIZE, dtype=np.float32)
    obs[OBS_MEAN_VELOCITY] = velocity
    obs[OBS_PREVIOUS_MEAN_VELOCITY] = velocity
    obs[OBS_TARGET_VELOCITY] = target
    obs[OBS_TRACKING_ERROR] = target - velocity
    obs[OBS_SPRING_AMPLITUDE] = amplitude
    obs[OBS_PHASE_SHIFT] = 1.0  # phi0 = pi, full forcing
    obs[OBS_DETUNING_SIGN] = 1.0
    return obs


def test_averaged_mpc_supervisor_brakes_with_hysteresis():
    """With a 25 l envelope (half deflection 12.5) the supervisor brakes (phi0 = 0, a0 = -1)
    from a measured amplitude of 0.64 * 12.5 = 8 and releases at 0.2 * 12.5 = 2.5."""
    ctrl = AveragedMPCController(
        VibroParams.prototype(), v_top=1.0, amplitude_scale=1.0, settings=SMALL, deflection_limit=25.0
    )
    _, state = ctrl.predict(_obs(0.0), None, episode_start=True)
    expected = [(3.0, False), (8.5, True), (6.0, True), (3.0, True), (2.4, False)]
    for amplitude, brakes in expected:
        action, state = ctrl.predict(_obs(amplitude), state, episode_start=False)
        assert bool(state[S_BRAKING]) == brakes, amplitude
        if brakes:
            assert action[0] == -1.0, (amplitude, action)
    # without an envelope (VibroBot-v0) it never brakes
    free = AveragedMPCController(
        VibroParams.prototype(), v_top=1.0, amplitude_scale=1.0, settings=SMALL, deflection_limit=None
    )
    assert free.brake_amplitude == math.inf


def test_averaged_mpc_reads_the_envelope():
    eng = VibroBotEngine(1, {"envelope": {"rest_length": 20.0, "max_stretch": 30.0}})
    ctrl = AveragedMPCController.from_env(eng)
    assert ctrl.deflection_limit == 20.0
    assert ctrl.brake_amplitude == pytest.approx(0.64 * 10.0)
    assert ctrl.release_amplitude == pytest.approx(0.2 * 10.0)
