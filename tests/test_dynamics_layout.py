"""The public contract of the exact core's compiled entry: slots, budget, phase folding, signs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PROTOTYPE

from vibrobot_env import advance, rest_state
from vibrobot_env.dynamics import (
    OUT_AMPLITUDE,
    OUT_ENVELOPE_EVENT,
    OUT_EVENT_TIME,
    OUT_MEAN_VELOCITY,
    OUT_N_SWITCHES,
    OUT_SIZE,
    OUT_STATUS,
    OUT_STUCK1,
    OUT_STUCK2,
    STATUS_OK,
    advance_in_place,
    fold_phase_shift,
    switch_budget,
)
from vibrobot_env.params import check_detuning_sign, check_detuning_signs


def test_out_slots_are_distinct_and_fit():
    slots = [
        OUT_STATUS,
        OUT_MEAN_VELOCITY,
        OUT_AMPLITUDE,
        OUT_STUCK1,
        OUT_STUCK2,
        OUT_N_SWITCHES,
        OUT_ENVELOPE_EVENT,
        OUT_EVENT_TIME,
    ]
    assert sorted(slots) == list(range(OUT_SIZE))


def test_advance_in_place_matches_advance():
    st = rest_state(PROTOTYPE, math.pi, 1)
    nu = PROTOTYPE.rotor_speed(1)
    speeds = np.array([[nu, nu - 0.02], [nu, nu]])
    durations = np.array([2.0, 30.0])
    ref = advance(PROTOTYPE, st, speeds, durations)
    work = st.copy()
    out = np.zeros(OUT_SIZE)
    advance_in_place(
        work,
        speeds,
        durations,
        PROTOTYPE.eps,
        PROTOTYPE.alpha,
        PROTOTYPE.beta,
        switch_budget(32.0),
        -np.inf,
        np.inf,
        out,
    )
    assert out[OUT_STATUS] == STATUS_OK
    np.testing.assert_array_equal(work, ref.state)
    assert out[OUT_MEAN_VELOCITY] == ref.mean_velocity
    assert out[OUT_AMPLITUDE] == ref.amplitude
    assert out[OUT_STUCK1] == ref.stuck_fraction[0] and out[OUT_STUCK2] == ref.stuck_fraction[1]
    assert out[OUT_N_SWITCHES] == ref.n_switches


def test_advance_in_place_leaves_the_state_if_it_raises_and_takes_strided_arrays():
    """The compiled entry works on a copy: an exception mid-way (a zero rotor speed in a later
    piece divides by zero) leaves the caller's state as it was; and strided state and output
    arrays (a column of a batch) are accepted, with the same result as contiguous ones."""
    st = rest_state(PROTOTYPE, math.pi, 1)
    nu = PROTOTYPE.rotor_speed(1)
    before = st.copy()
    with pytest.raises(ZeroDivisionError):
        advance_in_place(
            st,
            np.array([[nu, nu], [0.0, 0.0]]),
            np.array([3.0, 1.0]),
            PROTOTYPE.eps,
            PROTOTYPE.alpha,
            PROTOTYPE.beta,
            switch_budget(4.0),
            -np.inf,
            np.inf,
            np.zeros(OUT_SIZE),
        )
    np.testing.assert_array_equal(st, before)
    speeds = np.array([[nu, nu]])
    durations = np.array([5.0])
    dense, out_dense = st.copy(), np.zeros(OUT_SIZE)
    args = (PROTOTYPE.eps, PROTOTYPE.alpha, PROTOTYPE.beta, switch_budget(5.0), -np.inf, np.inf)
    advance_in_place(dense, speeds, durations, *args, out_dense)
    states = np.tile(st, (2, 1)).T.copy()  # columns: strided states
    outs = np.zeros((OUT_SIZE, 2))
    advance_in_place(states[:, 0], speeds, durations, *args, outs[:, 0])
    np.testing.assert_array_equal(states[:, 0], dense)
    np.testing.assert_array_equal(outs[:, 0], out_dense)


def test_switch_budget():
    assert switch_budget(0.0) == 10_000
    assert switch_budget(2.5) == 13_000
    assert switch_budget(3.0) == 13_000


def test_fold_phase_shift_scalar_and_array():
    assert fold_phase_shift(0.5) == 0.5
    assert fold_phase_shift(2 * math.pi - 0.5) == pytest.approx(0.5, abs=1e-15)
    assert fold_phase_shift(-0.5) == pytest.approx(0.5, abs=1e-15)
    assert fold_phase_shift(math.pi) == math.pi
    x = np.linspace(-20.0, 20.0, 4001)
    got = fold_phase_shift(x)
    c = np.mod(x, 2 * math.pi)
    np.testing.assert_array_equal(got, np.where(c > math.pi, 2 * math.pi - c, c))
    assert got.min() >= 0.0 and got.max() <= math.pi


def test_check_detuning_signs():
    np.testing.assert_array_equal(check_detuning_signs([1, -1.0, 1]), [1, -1, 1])
    assert check_detuning_signs(-1).shape == ()
    assert check_detuning_sign(-1.0) == -1
    with pytest.raises(ValueError, match="must be \\+1 or -1, got 0"):
        check_detuning_signs([1, 0])
    with pytest.raises(ValueError, match="detuning_sign"):
        check_detuning_signs(["a"])
