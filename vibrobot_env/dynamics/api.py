"""Python API of the exact core: :func:`simulate`, :func:`advance`, :func:`advance_batch`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vibrobot_env.dynamics.envelope import (
    SpringEnvelope,
    deflection_limits,
    envelope_event_name,
)
from vibrobot_env.dynamics.events import MAX_ITER
from vibrobot_env.dynamics.inputs import (
    MAX_DURATION,
    InputTypeError,
    check_angle,
    check_params,
    check_sign,
    describe,
    real_array,
)
from vibrobot_env.dynamics.integrator import advance_in_place, advance_many, integrate
from vibrobot_env.dynamics.state_layout import (
    ENVELOPE_NONE,
    OUT_AMPLITUDE,
    OUT_ENVELOPE_EVENT,
    OUT_EVENT_TIME,
    OUT_MEAN_VELOCITY,
    OUT_N_SWITCHES,
    OUT_SIZE,
    OUT_STATUS,
    OUT_STUCK1,
    OUT_STUCK2,
    PHI1,
    PHI2,
    STATE_SIZE,
    STATUS_OK,
    STATUS_TOO_MANY_SWITCHES,
    switch_budget,
)
from vibrobot_env.dynamics.states import check_state, check_states, rest_state
from vibrobot_env.params import VibroParams

#: Rows of the first buffer of :func:`simulate`'s switch log; the compiled integrator doubles
#: it whenever it is full (:func:`~vibrobot_env.dynamics.integrator.log_switch`).
SWITCH_LOG_FIRST_ROWS = 1024


class SwitchAccumulationError(RuntimeError):
    """Raised when switches accumulate (Zeno-like) beyond the per-call bound."""


def _status_error(status: int, budget: int, duration: float, where: str = "") -> Exception:
    if status == STATUS_TOO_MANY_SWITCHES:
        return SwitchAccumulationError(
            f"more than {budget} stick/slip switches in one call{where} (the bound "
            f"switch_budget({duration:g}) = {budget}): switches accumulate (Zeno-like); "
            "shorten the interval or check the parameters"
        )
    return SwitchAccumulationError(
        f"degenerate contact{where}: the event search made {MAX_ITER} iterations in one segment"
    )


def _check_durations(du: np.ndarray, name: str = "durations") -> None:
    """Finite, >= 0 and at most MAX_DURATION in total per system (the last axis)."""
    if not np.all(np.isfinite(du)) or np.any(du < 0.0):
        bad = du[~(np.isfinite(du) & (du >= 0.0))]
        raise ValueError(f"{name} must be finite and >= 0, got {bad[0]!r} in {describe(du)}")
    with np.errstate(over="ignore"):
        totals = du.sum(axis=-1) if du.ndim else du
    if np.any(totals > MAX_DURATION):
        worst = float(np.max(totals))
        raise ValueError(
            f"{name} add up to {worst:g} time units, more than MAX_DURATION = {MAX_DURATION:g} for one call"
        )


def _check_speeds(params: VibroParams, speeds: np.ndarray, what: str = "rotor speed") -> None:
    for nu in np.unique(speeds):
        params.check_rotor_speed(nu, what)


def _check_pieces(params: VibroParams, speeds: object, durations: object):
    sp = real_array(speeds, "speeds")
    du = real_array(durations, "durations")
    if sp.ndim == 1:
        sp = sp[None, :]
    du = np.atleast_1d(du)
    if sp.ndim != 2 or sp.shape[1] != 2 or sp.shape[0] == 0:
        raise ValueError(
            f"speeds must have shape (K, 2) of (nu1, nu2) with K >= 1 pieces, or (2,), got {sp.shape}"
        )
    if du.shape != (sp.shape[0],):
        raise ValueError(f"durations must have shape ({sp.shape[0]},), got {du.shape}")
    _check_durations(du)
    _check_speeds(params, sp)
    return np.ascontiguousarray(sp), np.ascontiguousarray(du)


@dataclass(frozen=True)
class StepResult:
    """Result of :func:`advance` over one control interval.

    Attributes
    ----------
    state: state at the end of the interval (layout in the module docstring).
    mean_velocity: ``(X(T) - X(0)) / T``, the interval's average velocity of the centre X.
    amplitude: amplitude of the half spring deflection ``y = (x2 - x1)/2`` at the end of the
        interval, ``sqrt(y^2 + (y'/nu)^2)`` with nu the mean rotor speed of the last piece run
        (the variable ``a`` of eq. 12 for a steady oscillation at the rotor frequency).
    stuck_fraction: fraction of the interval each body spent stuck, shape (2,).
    n_switches: number of contact-mode switches in the interval.
    envelope_event: ``'collision'`` or ``'over_stretch'`` if the spring envelope was hit (the
        integration then stopped there), else None.
    event_time: time of that event since the start of the interval, else None.

    When the envelope is hit, "the interval" is ``[0, event_time]``: ``state`` is the state at
    contact and the mean velocity, amplitude and stuck fractions refer to that interval.
    """

    state: np.ndarray
    mean_velocity: float
    amplitude: float
    stuck_fraction: np.ndarray
    n_switches: int
    envelope_event: str | None = None
    event_time: float | None = None


@dataclass(frozen=True)
class BatchStepResult:
    """Result of :func:`advance_batch`: the fields of :class:`StepResult` stacked over N.

    ``envelope_event`` holds the codes ``ENVELOPE_NONE`` (0), ``ENVELOPE_COLLISION`` (1),
    ``ENVELOPE_OVER_STRETCH`` (2) and ``event_time`` the event times (NaN where none).
    """

    states: np.ndarray
    mean_velocity: np.ndarray
    amplitude: np.ndarray
    stuck_fraction: np.ndarray
    n_switches: np.ndarray
    envelope_event: np.ndarray | None = None
    event_time: np.ndarray | None = None


def advance(
    params: VibroParams,
    state: object,
    speeds: object,
    durations: object,
    envelope: SpringEnvelope | None = None,
) -> StepResult:
    """Advance one system through K consecutive pieces of constant rotor speeds.

    Parameters
    ----------
    params: plant parameters.
    state: initial state, shape (8,) (see the module docstring); it is not modified.
    speeds: rotor speeds ``(nu1, nu2)`` of each piece, shape (K, 2) with K >= 1, or (2,).
    durations: duration of each piece [dimensionless time], shape (K,) or scalar, >= 0, at
        most ``MAX_DURATION`` (1e12) in total.
    envelope: optional spring envelope; the integration stops when it is hit
        (:attr:`StepResult.envelope_event`).  None: no envelope (as before).
    """
    check_params(params)
    st = check_state(state)
    sp, du = _check_pieces(params, speeds, durations)
    d_min, d_max = deflection_limits(envelope)
    out = np.zeros(OUT_SIZE)
    total = float(du.sum())
    budget = switch_budget(total)
    advance_in_place(st, sp, du, params.eps, params.alpha, params.beta, budget, d_min, d_max, out)
    if out[OUT_STATUS] != STATUS_OK:
        raise _status_error(int(out[OUT_STATUS]), budget, total)
    hit = out[OUT_ENVELOPE_EVENT] != ENVELOPE_NONE
    return StepResult(
        st,
        float(out[OUT_MEAN_VELOCITY]),
        float(out[OUT_AMPLITUDE]),
        out[OUT_STUCK1 : OUT_STUCK2 + 1].copy(),
        int(out[OUT_N_SWITCHES]),
        envelope_event_name(out[OUT_ENVELOPE_EVENT]),
        float(out[OUT_EVENT_TIME]) if hit else None,
    )


def _per_system(value: object, n: int, name: str, single: tuple[type, ...], kind: str, plural: str) -> list:
    """``value`` for each of n systems: one value of the ``single`` types (``kind``) repeated,
    or an iterable of n values (``plural``; checked by the caller)."""
    if isinstance(value, single):
        return [value] * n
    try:
        if isinstance(value, (str, bytes, dict)):
            raise TypeError
        values = list(value)  # type: ignore[call-overload]
    except TypeError:
        raise InputTypeError(
            f"{name} must be {kind} or a sequence of {n} of them, got {describe(value)}"
        ) from None
    if len(values) != n:
        raise ValueError(f"{name}: got {len(values)} {plural} for {n} states")
    return values


def _batch_pieces(n: int, speeds: object, durations: object) -> tuple[np.ndarray, np.ndarray]:
    """Speeds (N, K, 2) and durations (N, K), C-contiguous, from the shapes advance_batch takes."""
    sp = real_array(speeds, "speeds")
    du = real_array(durations, "durations")
    if sp.ndim == 1:
        sp = sp[None, :]
    if sp.ndim == 2:
        sp = np.broadcast_to(sp, (n, *sp.shape))
    if du.ndim == 0:
        du = du[None]
    if du.ndim == 1:
        du = np.broadcast_to(du, (n, du.shape[0]))
    if sp.ndim != 3 or sp.shape[0] != n or sp.shape[2] != 2 or du.shape != sp.shape[:2] or sp.shape[1] == 0:
        raise ValueError(
            f"speeds must be (N, K, 2), (K, 2) or (2,) and durations (N, K), (K,) or a scalar "
            f"(K = 1), with N = {n} and K >= 1; got {np.shape(speeds)} and {np.shape(durations)}"
        )
    _check_durations(du)
    return np.ascontiguousarray(sp), np.ascontiguousarray(du)


def _check_batch_speeds(plist: list[VibroParams], sp: np.ndarray) -> None:
    """Check each system's rotor speeds against its own parameters (once per parameter set)."""
    systems: dict[int, list[int]] = {}
    for i, p in enumerate(plist):
        systems.setdefault(id(p), []).append(i)
    for rows in systems.values():
        p = plist[rows[0]]
        try:
            _check_speeds(p, sp[rows])
        except ValueError:
            for i in rows:  # name the first system whose own speeds are illegal
                _check_speeds(p, sp[i], f"rotor speed of system {i}")
            raise


def advance_batch(
    params: VibroParams | list[VibroParams],
    states: object,
    speeds: object,
    durations: object,
    envelope: SpringEnvelope | list[SpringEnvelope | None] | None = None,
) -> BatchStepResult:
    """Advance N independent systems in one compiled call, in parallel over the cores.

    ``states`` is (N, 8); ``speeds`` is (N, K, 2), or (K, 2) or (2,) (one piece) shared by
    all; ``durations`` is (N, K), or (K,) shared by all, or a scalar (K = 1).  ``params`` is
    one :class:`VibroParams` or a sequence of N of them (domain randomisation); each system's
    speeds are checked against its own parameters.  ``envelope`` is one
    :class:`SpringEnvelope` (or None) or a sequence of N.  The input states are not modified.
    """
    st = real_array(states, "states")
    if st.ndim != 2 or st.shape[1] != STATE_SIZE:
        raise ValueError(f"states must have shape (N, {STATE_SIZE}), got {st.shape}")
    n = st.shape[0]
    check_states(st, "states")
    plist = _per_system(params, n, "params", (VibroParams,), "a VibroParams", "parameter sets")
    for i, p in enumerate(plist):
        check_params(p, "params" if isinstance(params, VibroParams) else f"params[{i}]")
    sp, du = _batch_pieces(n, speeds, durations)
    _check_batch_speeds(plist, sp)
    eps = np.array([p.eps for p in plist])
    alpha = np.array([p.alpha for p in plist])
    beta = np.array([p.beta for p in plist])
    totals = du.sum(axis=1)
    maxsw = np.array([switch_budget(float(t)) for t in totals], dtype=np.int64)
    elist = _per_system(
        envelope, n, "envelope", (SpringEnvelope, type(None)), "a SpringEnvelope or None", "envelopes"
    )
    limits = np.empty((n, 2))
    for i, e in enumerate(elist):
        try:
            limits[i] = deflection_limits(e)
        except TypeError as err:
            raise InputTypeError(f"{err} (envelope of system {i})") from None
    out = np.zeros((n, OUT_SIZE))
    advance_many(
        st,
        np.ascontiguousarray(sp),
        np.ascontiguousarray(du),
        eps,
        alpha,
        beta,
        maxsw,
        np.ascontiguousarray(limits[:, 0]),
        np.ascontiguousarray(limits[:, 1]),
        out,
    )
    failed = np.flatnonzero(out[:, OUT_STATUS] != STATUS_OK)
    if failed.size:
        i = int(failed[0])
        raise _status_error(int(out[i, OUT_STATUS]), int(maxsw[i]), float(totals[i]), f" (system {i})")
    codes = out[:, OUT_ENVELOPE_EVENT].astype(np.int64)
    return BatchStepResult(
        st,
        out[:, OUT_MEAN_VELOCITY].copy(),
        out[:, OUT_AMPLITUDE].copy(),
        out[:, OUT_STUCK1 : OUT_STUCK2 + 1].copy(),
        out[:, OUT_N_SWITCHES].astype(np.int64),
        codes,
        np.where(codes != ENVELOPE_NONE, out[:, OUT_EVENT_TIME], np.nan),
    )


@dataclass(frozen=True)
class Trajectory:
    """Sampled solution of eqs. (6)-(8), as returned by :func:`simulate`.

    Arrays have the length of ``t``.  ``X = (x1 + x2)/2`` is the centre of the robot;
    ``mode1``/``mode2`` are the contact modes (+1/-1 sliding, 0 stuck); ``phi1``/``phi2`` the
    rotor angles.  ``final_state`` is the state at ``t[-1]`` and ``n_switches`` the number of
    contact-mode switches in ``[0, t[-1]]``.  Every switch is logged: ``switch_times`` (when),
    ``switch_bodies`` (0 or 1) and ``switch_modes`` (the body's new mode: +1/-1 sliding, 0 stuck).

    With a spring envelope (``simulate(..., envelope=...)``) that is hit, ``event`` is
    ``'collision'`` or ``'over_stretch'`` and ``event_time`` its time: the integration stopped
    there, the arrays hold only the samples with ``t <= event_time`` (the requested times after
    the event are absent, so nothing is NaN), and ``final_state`` is the state at contact.
    Otherwise ``event`` and ``event_time`` are None.
    """

    t: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    X: np.ndarray
    mode1: np.ndarray
    mode2: np.ndarray
    phi1: np.ndarray
    phi2: np.ndarray
    final_state: np.ndarray
    n_switches: int
    switch_times: np.ndarray
    switch_bodies: np.ndarray
    switch_modes: np.ndarray
    event: str | None = None
    event_time: float | None = None

    def mean_velocity(self, t_start: float, t_end: float | None = None) -> float:
        """Average velocity ``(X(t_end) - X(t_start)) / (t_end - t_start)`` (nearest samples)."""
        i0 = int(np.searchsorted(self.t, t_start))
        i1 = len(self.t) - 1 if t_end is None else int(np.searchsorted(self.t, t_end))
        i1 = min(i1, len(self.t) - 1)
        if i1 <= i0:
            raise ValueError(f"empty averaging window [{t_start}, {t_end}]")
        return float((self.X[i1] - self.X[i0]) / (self.t[i1] - self.t[i0]))


def simulate(
    params: VibroParams,
    phi0: float,
    detuning_sign: int,
    t_eval: object,
    state0: object | None = None,
    envelope: SpringEnvelope | None = None,
) -> Trajectory:
    """Integrate eqs. (6)-(8) exactly and sample the solution at ``t_eval``.

    Parameters
    ----------
    params: plant parameters.
    phi0: phase shift phi0 between the rotors [rad] (sets ``phi2(0) = phi0`` for the default
        start; ignored for the angles when ``state0`` is given); ``|phi0| <= PHASE_LIMIT``
        (1e6 rad, see :mod:`~vibrobot_env.dynamics.inputs`).
    detuning_sign: +1 or -1; both rotors turn at ``nu = sqrt(2) + detuning_sign eps delta``.
    t_eval: increasing sample times >= 0 [dimensionless], at most ``MAX_DURATION`` (1e12);
        the state is given at t = 0.
    state0: initial state (8,), default: rest at the origin with ``phi1 = 0``, ``phi2 = phi0``.
    envelope: optional spring envelope: stop at its first crossing (see :class:`Trajectory`).

    Memory: the samples take 48 bytes per entry of ``t_eval``; the switch log grows with the
    switches actually made (24 bytes each, at most doubled while it grows), not with the
    switch bound, so a long horizon with few samples stays small (about 1 switch per time
    unit at the prototype: ~70 MB for ``t_eval = [0, 3e6]``).
    """
    check_params(params)
    sign = check_sign(detuning_sign)
    phi0 = check_angle(phi0, "phi0")
    t = real_array(t_eval, "t_eval")
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t_eval must be a non-empty 1-d array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"t_eval must be finite, got {describe(t_eval)}")
    if t[0] < 0.0:
        raise ValueError(f"t_eval must start at t >= 0, got t_eval[0] = {float(t[0])!r}")
    if t.size > 1 and np.any(np.diff(t) <= 0.0):
        i = int(np.flatnonzero(np.diff(t) <= 0.0)[0])
        raise ValueError(
            f"t_eval must be strictly increasing; t_eval[{i}] = {float(t[i])!r} >= "
            f"t_eval[{i + 1}] = {float(t[i + 1])!r}"
        )
    if t[-1] > MAX_DURATION:
        raise ValueError(
            f"t_eval must end at t <= MAX_DURATION = {MAX_DURATION:g}, got t_eval[-1] = {float(t[-1])!r}"
        )
    d_min, d_max = deflection_limits(envelope)
    nu = params.rotor_speed(sign)
    st = rest_state(params, phi0, sign) if state0 is None else check_state(state0, "state0")
    phi_init = st[PHI1 : PHI2 + 1].copy()
    samples = np.zeros((t.size, 6))
    speeds = np.array([[nu, nu]])
    durations = np.array([t[-1]])
    max_sw = switch_budget(float(t[-1]))
    events = np.zeros((SWITCH_LOG_FIRST_ROWS, 3))
    status, _, _, _, n_sw, hit, t_end, n_written, _, events = integrate(
        st,
        speeds,
        durations,
        params.eps,
        params.alpha,
        params.beta,
        t,
        samples,
        max_sw,
        events,
        True,
        d_min,
        d_max,
    )
    if status != STATUS_OK:
        raise _status_error(status, max_sw, float(t[-1]))
    events = events[:n_sw]
    event_time = None
    if hit != ENVELOPE_NONE:
        event_time = float(t_end)
        if n_written == 0 and t[0] <= event_time:  # outside the envelope from the start
            samples[0] = (st[0], st[1], st[2], st[3], st[6], st[7])
            n_written = 1
        t, samples = t[:n_written], samples[:n_written]
    x1, x2 = samples[:, 0], samples[:, 1]
    return Trajectory(
        t=t,
        x1=x1.copy(),
        x2=x2.copy(),
        v1=samples[:, 2].copy(),
        v2=samples[:, 3].copy(),
        X=0.5 * (x1 + x2),
        mode1=samples[:, 4].astype(np.int8),
        mode2=samples[:, 5].astype(np.int8),
        phi1=phi_init[0] + nu * t,
        phi2=phi_init[1] + nu * t,
        final_state=st,
        n_switches=n_sw,
        switch_times=events[:, 0].copy(),
        switch_bodies=events[:, 1].astype(np.int8),
        switch_modes=events[:, 2].astype(np.int8),
        event=envelope_event_name(hit),
        event_time=event_time,
    )
