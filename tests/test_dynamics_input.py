"""Hostile input to the public entries of the physics core (issue 13, item 12).

simulate, advance, advance_batch, make_state, rest_state and check_state refuse bad arguments
with a TypeError or ValueError that names the argument and the value, and never compute
something silently different.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PROTOTYPE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vibrobot_env import (
    SwitchAccumulationError,
    VibroParams,
    advance,
    advance_batch,
    dynamics,
    make_state,
    rest_state,
    simulate,
)
from vibrobot_env.dynamics import (
    MAX_DURATION,
    PHASE_LIMIT,
    PHI1,
    PHI2,
    InputTypeError,
    SpringEnvelope,
    check_state,
)

#: lighter rotors: speeds up to 1/sqrt(0.3) = 1.83 keep the bodies on the plane
LIGHT = PROTOTYPE.replace(alpha=0.3)
REST = rest_state(PROTOTYPE, 1.0, 1)


# ----------------------------------------------------------------------------- (a) huge angles
def _state_with_angle(slot: int, angle: float) -> np.ndarray:
    state = REST.copy()
    state[slot] = angle
    return state


HUGE_ANGLE_CALLS = {
    "simulate phi0": lambda a: simulate(PROTOTYPE, a, 1, [0.0, 10.0]),
    "rest_state phi0": lambda a: rest_state(PROTOTYPE, a),
    "make_state phi1": lambda a: make_state(PROTOTYPE, phi1=a),
    "make_state phi2": lambda a: make_state(PROTOTYPE, phi2=a),
    "check_state phi1": lambda a: check_state(_state_with_angle(PHI1, a)),
    "advance phi2": lambda a: advance(PROTOTYPE, _state_with_angle(PHI2, a), [1.4, 1.4], 1.0),
    "simulate state0": lambda a: simulate(PROTOTYPE, 0.0, 1, [0.0, 1.0], state0=_state_with_angle(PHI1, a)),
    "advance_batch": lambda a: advance_batch(
        PROTOTYPE, np.stack([REST, _state_with_angle(PHI2, a)]), [1.4, 1.4], 1.0
    ),
}


@pytest.mark.parametrize("angle", [1e17, 1e300, -2.5e6, np.float64(1e7)])
@pytest.mark.parametrize("call", sorted(HUGE_ANGLE_CALLS))
def test_angles_beyond_the_limit_are_refused_naming_the_value(call, angle):
    """1e17 used to give silently another trajectory (the increments nu*tau vanished below the
    spacing of doubles, 16 rad) and 1e300 a misleading 'degenerate contact' error."""
    with pytest.raises(ValueError, match="too large to reduce") as err:
        HUGE_ANGLE_CALLS[call](angle)
    assert repr(float(angle)) in str(err.value)
    assert "phi" in str(err.value)


def test_angles_up_to_the_limit_are_used_as_given():
    """Accepted angles are not reduced on entry (results stay bit-identical); at the limit the
    trajectory still agrees closely with the one from the reduced angle."""
    t = np.linspace(0.0, 100.0, 201)
    for angle in (PHASE_LIMIT, -PHASE_LIMIT, 7.0, 100.0):
        traj = simulate(PROTOTYPE, angle, 1, t)
        assert traj.phi2[0] == angle
        assert make_state(PROTOTYPE, phi1=angle)[PHI1] == angle
        reduced = simulate(PROTOTYPE, math.fmod(angle, 2.0 * math.pi), 1, t)
        assert traj.n_switches == reduced.n_switches
        np.testing.assert_allclose(traj.X, reduced.X, rtol=0.0, atol=1e-7)


# ----------------------------------------------------------------------------- (b) per-system speeds
def test_batch_checks_each_systems_speeds_against_its_own_parameters():
    """Speed 1.7 lifts the prototype's bodies off but is legal for LIGHT: it used to be checked
    against every system's parameters."""
    states = np.stack([REST, rest_state(LIGHT, 1.0, 1)])
    speeds = np.array([[[1.4, 1.4]], [[1.7, 1.7]]])
    result = advance_batch([PROTOTYPE, LIGHT], states, speeds, [[3.0], [3.0]])
    for i, prm in enumerate((PROTOTYPE, LIGHT)):
        single = advance(prm, states[i], speeds[i], [3.0])
        assert np.array_equal(result.states[i], single.state)
        assert result.mean_velocity[i] == single.mean_velocity
    with pytest.raises(ValueError, match=r"system 0 nu = 1\.7 .*\(9\)"):
        advance_batch([PROTOTYPE, LIGHT], states, speeds[::-1], [[3.0], [3.0]])
    with pytest.raises(ValueError, match=r"system 2 nu = 1\.7"):
        advance_batch(
            [LIGHT, PROTOTYPE, PROTOTYPE],
            np.stack([REST] * 3),
            [[[1.7, 1.7]], [[1.4, 1.4]], [[1.4, 1.7]]],
            1.0,
        )


# ----------------------------------------------------------------------------- (c) scalar durations
def test_batch_takes_a_scalar_duration_as_one_piece():
    states = np.stack([REST, rest_state(PROTOTYPE, 2.0, -1)])
    reference = advance_batch(PROTOTYPE, states, [[1.4, 1.42]], [2.5])
    for speeds in ([1.4, 1.42], [[1.4, 1.42]], [[[1.4, 1.42]], [[1.4, 1.42]]]):
        for duration in (2.5, np.float64(2.5), np.array(2.5)):
            result = advance_batch(PROTOTYPE, states, speeds, duration)
            assert np.array_equal(result.states, reference.states)
            assert np.array_equal(result.mean_velocity, reference.mean_velocity)
    single = advance(PROTOTYPE, REST, [1.4, 1.42], 2.5)
    assert np.array_equal(single.state, reference.states[0])
    with pytest.raises(ValueError, match="durations"):
        advance_batch(PROTOTYPE, states, [[1.4, 1.4], [1.41, 1.41]], 2.5)  # two pieces, one duration


# ----------------------------------------------------------------------------- (d) params type
PARAMS_CALLS = {
    "simulate": lambda p: simulate(p, 1.0, 1, [0.0, 1.0]),
    "advance": lambda p: advance(p, REST, [1.4, 1.4], 1.0),
    "advance_batch": lambda p: advance_batch(p, REST[None], [1.4, 1.4], 1.0),
    "advance_batch list": lambda p: advance_batch([PROTOTYPE, p], np.stack([REST, REST]), [1.4, 1.4], 1.0),
    "make_state": lambda p: make_state(p),
    "rest_state": lambda p: rest_state(p, 1.0),
}


@pytest.mark.parametrize(
    "params", [{"eps": 0.05, "alpha": 0.4, "beta": 4.0}, None, "prototype", 3, VibroParams]
)
@pytest.mark.parametrize("call", sorted(PARAMS_CALLS))
def test_params_that_are_not_vibroparams_are_refused_naming_the_type(call, params):
    with pytest.raises(TypeError, match=r"params(\[1\])? must be a VibroParams") as err:
        PARAMS_CALLS[call](params)
    assert type(params).__name__ in str(err.value)


# ----------------------------------------------------------------------------- (e) switch bound
@pytest.mark.parametrize("bound", [3, 4, 5, 6, 7])
@pytest.mark.parametrize("phi0", [0.0, math.pi])
def test_switch_bound_message_names_the_bound(monkeypatch, bound, phi0):
    """At phi0 = 0 both bodies switch together, so the count jumps past the bound by 2; the
    message used to say 'more than <count - 1>'."""
    monkeypatch.setattr(dynamics.api, "switch_budget", lambda duration: bound)
    calls = [
        lambda: advance(PROTOTYPE, rest_state(PROTOTYPE, phi0, 1), [1.4, 1.4], 100.0),
        lambda: advance_batch(PROTOTYPE, rest_state(PROTOTYPE, phi0, 1)[None], [[1.4, 1.4]], [100.0]),
        lambda: simulate(PROTOTYPE, phi0, 1, [0.0, 100.0]),
    ]
    for call in calls:
        with pytest.raises(SwitchAccumulationError, match=f"more than {bound} stick/slip"):
            call()


# ----------------------------------------------------------------------------- hostile input
BAD_INPUT = [
    # (call, exception, message pattern)
    (lambda: simulate(PROTOTYPE, True, 1, [0.0, 1.0]), InputTypeError, "phi0 .*True"),
    (lambda: simulate(PROTOTYPE, "1.0", 1, [0.0, 1.0]), InputTypeError, "phi0 .*'1.0'"),
    (lambda: simulate(PROTOTYPE, 1 + 1j, 1, [0.0, 1.0]), InputTypeError, "phi0"),
    (lambda: simulate(PROTOTYPE, [1.0], 1, [0.0, 1.0]), InputTypeError, "phi0"),
    (lambda: simulate(PROTOTYPE, 10**400, 1, [0.0, 1.0]), ValueError, "phi0 must be finite"),
    (lambda: simulate(PROTOTYPE, np.inf, 1, [0.0, 1.0]), ValueError, "phi0 must be finite"),
    (lambda: simulate(PROTOTYPE, 1.0, True, [0.0, 1.0]), InputTypeError, "detuning_sign .*True"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, [False, True]), InputTypeError, "t_eval .*bools"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, ["0", "1"]), InputTypeError, "t_eval .*strings"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, np.array([0, 1 + 1j])), InputTypeError, "t_eval .*complex"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, [[0.0], [1.0, 2.0]]), InputTypeError, "t_eval .*rectangular"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, [0.0, np.inf]), ValueError, "t_eval must be finite"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, [0.0, 1e300]), ValueError, "t_eval.*MAX_DURATION.*1e\\+300"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, None), InputTypeError, "t_eval"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, [0.0, 1.0], state0="x"), InputTypeError, "state0"),
    (lambda: simulate(PROTOTYPE, 1.0, 1, [0.0, 1.0], envelope=(1, 2)), TypeError, "envelope"),
    (lambda: advance(PROTOTYPE, REST, np.zeros((0, 2)), []), ValueError, "speeds .*K >= 1"),
    (lambda: advance(PROTOTYPE, REST, [], 1.0), ValueError, "speeds"),
    (lambda: advance(PROTOTYPE, REST, None, 1.0), InputTypeError, "speeds .*None"),
    (lambda: advance(PROTOTYPE, REST, [True, True], 1.0), InputTypeError, "speeds .*bools"),
    (lambda: advance(PROTOTYPE, REST, [[1.4], [1.4, 1.4]], [1, 1]), InputTypeError, "speeds"),
    (lambda: advance(PROTOTYPE, REST, [np.nan, 1.4], 1.0), ValueError, "rotor speed .*nan"),
    (lambda: advance(PROTOTYPE, REST, [1.4, 1.4], True), InputTypeError, "durations .*bools"),
    (lambda: advance(PROTOTYPE, REST, [1.4, 1.4], "1"), InputTypeError, "durations .*strings"),
    (lambda: advance(PROTOTYPE, REST, [1.4, 1.4], -1.0), ValueError, "durations .*-1.0"),
    (lambda: advance(PROTOTYPE, REST, [1.4, 1.4], np.nan), ValueError, "durations .*nan"),
    (lambda: advance(PROTOTYPE, REST, [1.4, 1.4], []), ValueError, "durations .*shape"),
    (
        lambda: advance(PROTOTYPE, REST, [[1.4, 1.4]] * 2, [1e308, 1e308]),
        ValueError,
        "durations add up to inf.*MAX_DURATION",
    ),
    (lambda: advance(PROTOTYPE, REST, [1.4, 1.4], 2 * MAX_DURATION), ValueError, "MAX_DURATION"),
    (lambda: advance(PROTOTYPE, np.zeros(8, bool), [1.4, 1.4], 1.0), InputTypeError, "state .*bools"),
    (lambda: advance(PROTOTYPE, [None] * 8, [1.4, 1.4], 1.0), InputTypeError, "state .*non-numbers"),
    (lambda: advance(PROTOTYPE, [], [1.4, 1.4], 1.0), ValueError, "state .*shape"),
    (lambda: advance(PROTOTYPE, REST, [1.4, 1.4], 1.0, envelope="tight"), TypeError, "envelope"),
    (lambda: advance_batch(PROTOTYPE, REST, [1.4, 1.4], 1.0), ValueError, "states .*shape"),
    (lambda: advance_batch(PROTOTYPE, [[None] * 8], [1.4, 1.4], 1.0), InputTypeError, "states"),
    (
        lambda: advance_batch(PROTOTYPE, REST[None], np.zeros((1, 0, 2)), np.zeros((1, 0))),
        ValueError,
        "K >= 1",
    ),
    (
        lambda: advance_batch(PROTOTYPE, np.stack([REST] * 3), np.full((3, 1, 2), 1.4), [1.0] * 3),
        ValueError,
        "durations",
    ),
    (lambda: advance_batch(PROTOTYPE, REST[None], [1.4, 1.4], -1.0), ValueError, "durations"),
    (
        lambda: advance_batch([PROTOTYPE], np.stack([REST] * 2), [1.4, 1.4], 1.0),
        ValueError,
        "1 parameter sets for 2 states",
    ),
    (
        lambda: advance_batch(iter([PROTOTYPE, 3]), np.stack([REST] * 2), [1.4, 1.4], 1.0),
        InputTypeError,
        r"params\[1\] .*int",
    ),
    (
        lambda: advance_batch(PROTOTYPE, np.stack([REST] * 2), [1.4, 1.4], 1.0, envelope=[None]),
        ValueError,
        "1 envelopes for 2 states",
    ),
    (
        lambda: advance_batch(PROTOTYPE, np.stack([REST] * 2), [1.4, 1.4], 1.0, envelope=[None, 1]),
        TypeError,
        "envelope .*system 1",
    ),
    (
        lambda: advance_batch(PROTOTYPE, np.stack([REST] * 2), [1.4, 1.4], 1.0, envelope="ab"),
        TypeError,
        "envelope must be a SpringEnvelope or None or a sequence",
    ),
    (lambda: make_state(PROTOTYPE, x1=True), InputTypeError, "x1 .*True"),
    (lambda: make_state(PROTOTYPE, v2="0"), InputTypeError, "v2 .*'0'"),
    (lambda: make_state(PROTOTYPE, x2=[1.0, 2.0]), InputTypeError, "x2"),
    (lambda: make_state(PROTOTYPE, v1=np.nan), ValueError, "v1 must be finite"),
    (lambda: make_state(PROTOTYPE, phi1=-np.inf), ValueError, "phi1 must be finite"),
    (lambda: make_state(PROTOTYPE, rotor_speeds=(np.nan, 1.4)), ValueError, r"rotor_speeds\[0\]"),
    (lambda: make_state(PROTOTYPE, rotor_speeds=(1.4, 5.0)), ValueError, r"rotor_speeds\[1\].*\(9\)"),
    (lambda: make_state(PROTOTYPE, rotor_speeds=(1.4,)), ValueError, "rotor_speeds .*shape"),
    (lambda: make_state(PROTOTYPE, rotor_speeds=1.4), ValueError, "rotor_speeds .*shape"),
    (lambda: make_state(PROTOTYPE, rotor_speeds=(True, True)), InputTypeError, "rotor_speeds"),
    (lambda: rest_state(PROTOTYPE, np.nan), ValueError, "phi0 must be finite"),
    (lambda: rest_state(PROTOTYPE, 1.0, 0), ValueError, "detuning_sign .*0"),
    (lambda: rest_state(PROTOTYPE, 1.0, np.True_), InputTypeError, "detuning_sign"),
    (lambda: check_state("abcdefgh"), InputTypeError, "state .*strings"),
    (lambda: check_state(np.zeros(8, complex)), InputTypeError, "state .*complex"),
    (lambda: check_state(np.array([object()] * 8)), InputTypeError, "state .*non-numbers"),
    (lambda: check_state(np.zeros(7)), ValueError, r"state must have shape \(8,\)"),
    (lambda: check_state(np.full(8, np.nan), "start"), ValueError, "start must be finite"),
    (lambda: check_state([0, 0, 0, 0, 0, 0, 2, 0]), ValueError, "modes must be -1, 0 or \\+1"),
]


@pytest.mark.parametrize("case", range(len(BAD_INPUT)))
def test_bad_input_gets_a_clear_error(case):
    call, exc, pattern = BAD_INPUT[case]
    with pytest.raises(exc, match=pattern):
        call()


def test_wrong_types_are_also_value_errors_for_old_callers():
    """Some wrong types were refused with ValueError before; callers that catch it still do."""
    for call in (lambda: simulate(PROTOTYPE, "x", 1, [0.0, 1.0]), lambda: check_state("abcdefgh")):
        with pytest.raises(ValueError):
            call()


def test_empty_batch_and_numeric_types_are_accepted():
    empty = advance_batch(PROTOTYPE, np.zeros((0, 8)), [[1.4, 1.4]], [1.0])
    assert empty.states.shape == (0, 8) and empty.n_switches.shape == (0,)
    reference = advance(PROTOTYPE, REST, [1.4, 1.42], 2.0)
    for speeds, duration in (
        ([np.float64(1.4), 1.42], np.int64(2)),
        (np.array([1.4, 1.42]), 2),
        ((1.4, 1.42), np.array([2.0])),
        (np.array([[1.4, 1.42]]), [2]),
    ):
        result = advance(PROTOTYPE, REST, speeds, duration)
        assert np.array_equal(result.state, reference.state)
    assert np.array_equal(
        make_state(PROTOTYPE, np.int32(0), 0, np.float32(0.5), 0, 1, 2),
        make_state(PROTOTYPE, 0.0, 0.0, 0.5, 0.0, 1.0, 2.0),
    )
    assert np.array_equal(rest_state(PROTOTYPE, np.float64(1.0), np.int8(1)), REST)


# ----------------------------------------------------------------------------- property: junk
JUNK = st.one_of(
    st.booleans(),
    st.text(max_size=5),
    st.none(),
    st.just(np.nan),
    st.just(np.inf),
    st.just(-np.inf),
    st.complex_numbers(allow_nan=False).filter(lambda z: z.imag != 0),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    st.just(object()),
    st.lists(st.lists(st.floats(0, 1), min_size=1, max_size=3), min_size=2, max_size=3).filter(
        lambda rows: len({len(r) for r in rows}) > 1
    ),
)

#: argument slot -> (call with the junk in that slot, words one of which the message names)
SLOTS = {
    "simulate phi0": (lambda v: simulate(PROTOTYPE, v, 1, [0.0, 1.0]), ("phi0",)),
    "simulate detuning_sign": (lambda v: simulate(PROTOTYPE, 1.0, v, [0.0, 1.0]), ("detuning_sign",)),
    "simulate t_eval": (lambda v: simulate(PROTOTYPE, 1.0, 1, v), ("t_eval",)),
    "simulate state0": (lambda v: simulate(PROTOTYPE, 1.0, 1, [0.0, 1.0], state0=v), ("state0",)),
    "simulate envelope": (lambda v: simulate(PROTOTYPE, 1.0, 1, [0.0, 1.0], envelope=v), ("envelope",)),
    "advance params": (lambda v: advance(v, REST, [1.4, 1.4], 1.0), ("params",)),
    "advance state": (lambda v: advance(PROTOTYPE, v, [1.4, 1.4], 1.0), ("state",)),
    "advance speeds": (lambda v: advance(PROTOTYPE, REST, v, 1.0), ("speeds", "rotor speed")),
    "advance durations": (lambda v: advance(PROTOTYPE, REST, [1.4, 1.4], v), ("durations",)),
    "batch params": (lambda v: advance_batch(v, REST[None], [1.4, 1.4], 1.0), ("params",)),
    "batch states": (lambda v: advance_batch(PROTOTYPE, v, [1.4, 1.4], 1.0), ("states",)),
    "batch speeds": (lambda v: advance_batch(PROTOTYPE, REST[None], v, 1.0), ("speeds", "rotor speed")),
    "batch durations": (lambda v: advance_batch(PROTOTYPE, REST[None], [1.4, 1.4], v), ("durations",)),
    "batch envelope": (
        lambda v: advance_batch(PROTOTYPE, REST[None], [1.4, 1.4], 1.0, envelope=v),
        ("envelope",),
    ),
    "make_state x1": (lambda v: make_state(PROTOTYPE, x1=v), ("x1",)),
    "make_state phi2": (lambda v: make_state(PROTOTYPE, phi2=v), ("phi2",)),
    "make_state rotor_speeds": (lambda v: make_state(PROTOTYPE, rotor_speeds=v), ("rotor_speeds",)),
    "rest_state phi0": (lambda v: rest_state(PROTOTYPE, v), ("phi0",)),
    "rest_state detuning_sign": (lambda v: rest_state(PROTOTYPE, 1.0, v), ("detuning_sign",)),
    "check_state": (lambda v: check_state(v), ("state",)),
}


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(slot=st.sampled_from(sorted(SLOTS)), junk=JUNK)
def test_junk_in_any_argument_is_refused_naming_the_argument(slot, junk):
    call, names = SLOTS[slot]
    if junk is None and slot in (
        "simulate envelope",
        "batch envelope",
        "simulate state0",
        "make_state rotor_speeds",
    ):
        return  # None is the default: no envelope, the rest state, the nominal speed
    with pytest.raises((TypeError, ValueError)) as err:
        call(junk)
    assert any(name in str(err.value) for name in names), (slot, junk, str(err.value))


@settings(max_examples=100, deadline=None)
@given(angle=st.floats(allow_nan=False, allow_infinity=False).filter(lambda a: abs(a) > PHASE_LIMIT))
def test_every_angle_beyond_the_limit_is_refused(angle):
    with pytest.raises(ValueError, match="too large to reduce"):
        make_state(PROTOTYPE, phi2=angle)
    with pytest.raises(ValueError, match="too large to reduce"):
        check_state(_state_with_angle(PHI1, angle))


def test_a_default_envelope_is_not_junk():
    assert simulate(PROTOTYPE, 1.0, 1, [0.0, 1.0], envelope=SpringEnvelope(2.0, 2.0)).event is None
