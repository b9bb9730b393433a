"""Every observation component, the reward's timing and the info table, pinned against a direct
simulation of the plant (:func:`vibrobot_env.simulate`) with a target that changes every step.

Plausible bugs these catch: a reward scored against the next interval's target, an
observation that shows the current target instead of the coming one, a "previous velocity"
that repeats the current one, a swapped or repeated component, a wrong normaliser, a stuck
fraction of one body only, an info key read from the wrong slot.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from vibrobot_env import VibroParams, make_state, simulate
from vibrobot_env.envs import data_contract

PERIODS = 2
STEPS = 12


def _stuck_time(traj, body: int, t0: float, t1: float) -> float:
    """Time body ``body`` spends stuck in [t0, t1], from the trajectory's switch log."""
    mode = float((traj.mode1 if body == 0 else traj.mode2)[0])
    times = [0.0]
    modes = [mode]
    for t, b, m in zip(traj.switch_times, traj.switch_bodies, traj.switch_modes, strict=True):
        if int(b) == body:
            times.append(float(t))
            modes.append(float(m))
    times.append(math.inf)
    stuck = 0.0
    for k, m in enumerate(modes):
        lo, hi = max(times[k], t0), min(times[k + 1], t1)
        if m == 0.0 and hi > lo:
            stuck += hi - lo
    return stuck


@pytest.fixture(scope="module", params=[(math.pi, 1), (math.pi / 8, -1)], ids=["pi+", "eighth_pi-"])
def run(request):
    """One episode at a fixed phi0 and detuning sign (no slewing, so the plant is
    ``simulate``'s), with a different target at every step.  At phi0 = pi/8, -Delta the two bodies
    stick for different times
    in the first steps."""
    phi0, sign = request.param
    params = VibroParams.prototype()
    env = gym.make(
        "vibrobot_env/VibroBot-v0", config={"periods_per_step": PERIODS, "max_episode_steps": STEPS}
    )
    targets = np.linspace(-2.0, 2.5, STEPS)[::-1].copy()
    np.random.default_rng(5).shuffle(targets)
    obs0, info0 = env.reset(
        seed=0, options={"state": [0.0, 0.0, 0.0, 0.0, 0.0, phi0], "target_schedule": targets.tolist()}
    )
    action = np.array([2 * phi0 / math.pi - 1, 0.5 * sign], dtype=np.float32)
    steps = [env.step(action) for _ in range(STEPS)]
    nu = params.rotor_speed(sign)
    period = PERIODS * 2 * math.pi / nu
    t_eval = period * np.arange(STEPS + 1)
    state0 = make_state(params, 0.0, 0.0, 0.0, 0.0, 0.0, phi0, rotor_speeds=(nu, nu))
    traj = simulate(params, phi0, sign, t_eval, state0=state0)
    engine = env.unwrapped.engine
    return {
        "obs0": obs0,
        "info0": info0,
        "steps": steps,
        "traj": traj,
        "targets": targets,
        "period": period,
        "nu": nu,
        "params": params,
        "phi0": phi0,
        "sign": sign,
        "v_top": engine.scales.velocity,
        "a_scale": engine.scales.amplitude,
    }


def _interval_velocity(r, k):
    traj = r["traj"]
    return (traj.X[k + 1] - traj.X[k]) / r["period"]


def test_amplitude_scale_is_eq35_limit(run):
    p = run["params"]
    assert run["a_scale"] == pytest.approx(p.beta / (math.sqrt(2.0) * p.delta), rel=1e-12)


@pytest.mark.parametrize("k", range(STEPS))
def test_every_observation_component_against_direct_simulation(run, k):
    obs, reward, terminated, truncated, info = run["steps"][k]
    traj, targets, v_top = run["traj"], run["targets"], run["v_top"]
    v = _interval_velocity(run, k)
    v_prev = _interval_velocity(run, k - 1) if k > 0 else 0.0
    coming = targets[min(k + 1, STEPS - 1)]
    y = 0.5 * (traj.x2[k + 1] - traj.x1[k + 1])
    vy = 0.5 * (traj.v2[k + 1] - traj.v1[k + 1])
    amp = math.hypot(y, vy / run["nu"])
    t0, t1 = k * run["period"], (k + 1) * run["period"]
    stuck = (_stuck_time(traj, 0, t0, t1) + _stuck_time(traj, 1, t0, t1)) / (2 * run["period"])
    expected = {
        "mean_velocity": v / v_top,
        "target_velocity": coming / v_top,
        "tracking_error": (coming - v) / v_top,
        "spring_amplitude": amp / run["a_scale"],
        "phase_shift": 2 * run["phi0"] / math.pi - 1,
        "detuning_sign": float(run["sign"]),
        "previous_mean_velocity": v_prev / v_top,
        "stuck_fraction": stuck,
    }
    assert data_contract.OBS_LAYOUT == tuple(expected)
    for name, value in expected.items():
        got = float(obs[data_contract.OBS_LAYOUT.index(name)])
        assert got == pytest.approx(value, abs=2e-6), name  # float32 observation
    if k < 2 and run["sign"] < 0:
        # the bodies stick for different times here, so a one-body stuck fraction is caught
        s1 = _stuck_time(traj, 0, t0, t1)
        s2 = _stuck_time(traj, 1, t0, t1)
        assert abs(s1 - s2) > 1e-3 * run["period"]
    # the reward scores this interval against this interval's target, not the coming one
    assert reward == pytest.approx(-abs(v - targets[k]) / v_top, abs=1e-9)
    assert not terminated
    assert truncated == (k == STEPS - 1)
    assert info["target"] == targets[k]
    assert info["mean_velocity"] == pytest.approx(v, abs=1e-9)
    assert info["X"] == pytest.approx(traj.X[k + 1], abs=1e-7)
    assert info["time"] == pytest.approx(t1, rel=1e-12)
    assert info["amplitude"] == pytest.approx(amp, abs=1e-9)
    assert info["stuck_fraction"] == pytest.approx(stuck, abs=1e-9)
    assert info["phase_shift"] == pytest.approx(run["phi0"], abs=1e-9)
    assert info["detuning_sign"] == run["sign"] and isinstance(info["detuning_sign"], int)
    switches = int(np.sum((traj.switch_times > t0) & (traj.switch_times <= t1)))
    assert abs(info["n_switches"] - switches) <= 1  # a switch exactly at a boundary may count on either side


def test_reset_observation_shows_first_target(run):
    obs0, info0 = run["obs0"], run["info0"]
    assert obs0[data_contract.OBS_TARGET_VELOCITY] == pytest.approx(run["targets"][0] / run["v_top"])
    assert obs0[data_contract.OBS_MEAN_VELOCITY] == 0.0
    assert obs0[data_contract.OBS_PREVIOUS_MEAN_VELOCITY] == 0.0
    assert obs0[data_contract.OBS_PHASE_SHIFT] == pytest.approx(2 * run["phi0"] / math.pi - 1)
    assert info0["time"] == 0.0 and info0["target"] == run["targets"][0]


def test_phase_and_sign_components_follow_the_plant_under_random_actions():
    env = gym.make("vibrobot_env/VibroBot-v0", config={"periods_per_step": 1, "max_episode_steps": 60})
    env.reset(seed=1)
    engine = env.unwrapped.engine
    rng = np.random.default_rng(0)
    prev_v = 0.0
    for _ in range(60):
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        obs, _, _, _, info = env.step(action)
        st = engine.states[0]
        c = (st[5] - st[4]) % (2 * math.pi)
        folded = min(c, 2 * math.pi - c)
        assert obs[data_contract.OBS_PHASE_SHIFT] == pytest.approx(2 * folded / math.pi - 1, abs=1e-6)
        assert obs[data_contract.OBS_DETUNING_SIGN] == (1.0 if action[1] >= 0 else -1.0)
        assert info["detuning_sign"] == (1 if action[1] >= 0 else -1)
        v_top = engine.scales.velocity
        assert obs[data_contract.OBS_PREVIOUS_MEAN_VELOCITY] == pytest.approx(prev_v / v_top, abs=1e-6)
        assert obs[data_contract.OBS_TRACKING_ERROR] == pytest.approx(
            obs[data_contract.OBS_TARGET_VELOCITY] - obs[data_contract.OBS_MEAN_VELOCITY], abs=1e-6
        )
        prev_v = info["mean_velocity"]


def test_info_builder_matches_the_table():
    outputs = np.arange(data_contract.N_OUTPUT, dtype=np.float64) + 0.5
    info = data_contract.info_from_outputs(outputs)
    assert tuple(info) == data_contract.INFO_KEYS
    for name, slot, kind in data_contract.INFO_FIELDS:
        assert info[name] == kind(outputs[slot]) and type(info[name]) is kind
    many = data_contract.infos_from_outputs(np.stack([outputs, outputs + 1]))
    for name, slot, _ in data_contract.INFO_FIELDS:
        np.testing.assert_array_equal(
            many[name], (np.stack([outputs, outputs + 1])[:, slot]).astype(many[name].dtype)
        )


def test_slot_names_are_unique_and_dense():
    for names in (
        data_contract.PARAM_SLOTS,
        data_contract.OUTPUT_SLOTS,
        data_contract.MEMORY_SLOTS,
        data_contract.OBS_LAYOUT,
    ):
        assert len(set(names)) == len(names)
    assert data_contract.RECORD_SIZE == sum(n for _, n in data_contract.RECORD_FIELDS)
    rec = np.arange(data_contract.RECORD_SIZE, dtype=np.float64)
    seen = np.concatenate([data_contract.record_field(rec, f) for f, _ in data_contract.RECORD_FIELDS])
    np.testing.assert_array_equal(seen, rec)
