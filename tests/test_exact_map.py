"""Tests of vibrobot_env.exact_map: the packaged exact steady-state map, its interpolation,
inverse, symmetry handling, file format and caches (its comparison with the averaged theory is
tested in test_paper_comparison.py).

Reference values are computed here with the exact core directly (``simulate`` from rest over a
long horizon, averaged over the last whole periods), independent of the map's chunk loop and
convergence test; no expected number is copied from the map code's output.
"""

from __future__ import annotations

import json
import math
from importlib import resources

import numpy as np
import pytest
from conftest import PROTOTYPE
from hypothesis import given, settings
from hypothesis import strategies as st

from vibrobot_env import exact_map as em
from vibrobot_env.controls import Controls
from vibrobot_env.dynamics import amplitude_of, make_state, simulate


@pytest.fixture(scope="module")
def vmap() -> em.VelocityMap:
    return em.exact_velocity_map()


def steady_from_rest(params, phi0, sign, n_periods=800, n_avg=40):
    """Mean velocity over the last ``n_avg`` of ``n_periods`` periods, and the final
    amplitude, from ``simulate`` started at rest (phi1 = 0, phi2 = phi0)."""
    period = params.excitation_period(sign)
    t = np.array([(n_periods - n_avg) * period, n_periods * period])
    traj = simulate(params, phi0, sign, t)
    v = (traj.X[1] - traj.X[0]) / (t[1] - t[0])
    return v, amplitude_of(traj.final_state, params.rotor_speed(sign))


def nearest_node(vmap, phi):
    return int(np.argmin(np.abs(vmap.phi0_grid - phi)))


# ============================================================================ packaged file
def test_packaged_file_loads_and_is_consistent(vmap):
    ref = resources.files("vibrobot_env").joinpath("data", em.DATA_FILE)
    with ref.open("rb") as fh:
        packaged = em.load_velocity_map(fh)
    assert packaged.meta["format_version"] == em.FORMAT_VERSION
    assert packaged.params == PROTOTYPE
    assert packaged.meta["params"] == {
        "eps": PROTOTYPE.eps,
        "alpha": PROTOTYPE.alpha,
        "beta": PROTOTYPE.beta,
        "delta": PROTOTYPE.delta,
    }
    assert "code_version" in packaged.meta and "settings" in packaged.meta
    np.testing.assert_array_equal(packaged.phi0_grid, em.default_grid())
    assert packaged.phi0_grid[0] == 0.0 and packaged.phi0_grid[-1] == math.pi
    n = packaged.phi0_grid.size
    assert packaged.velocity_grid.shape == (2, n)
    assert packaged.converged.all(), "every node of the packaged map must have converged"
    assert np.all(packaged.residual <= packaged.tolerance)
    assert np.all(np.isfinite(packaged.settle_time)) and np.all(packaged.settle_time >= 0)
    assert np.all(packaged.settle_time <= packaged.converge_time)
    # exact_velocity_map() serves the packaged map for the prototype
    np.testing.assert_array_equal(vmap.velocity_grid, packaged.velocity_grid)
    np.testing.assert_array_equal(vmap.amplitude_grid, packaged.amplitude_grid)


@pytest.mark.parametrize("sign", [1, -1])
@pytest.mark.parametrize("phi", [math.pi, math.pi / 2, 0.157, 0.0])
def test_packaged_map_matches_fresh_simulation(vmap, sign, phi):
    """Nodes at pi, pi/2, in the stick-slip region (~0.157) and at 0."""
    i = nearest_node(vmap, phi)
    phi0 = float(vmap.phi0_grid[i])
    v_ref, a_ref = steady_from_rest(PROTOTYPE, phi0, sign)
    r = vmap.row(sign)
    assert vmap.velocity_grid[r, i] == pytest.approx(v_ref, rel=2e-5, abs=2e-6)
    assert vmap.amplitude_grid[r, i] == pytest.approx(a_ref, rel=1e-4, abs=1e-6)
    # the 1 %-settling time is consistent with the trajectory: from it on the 5-period means
    # stay within 1 % (+1e-3) of the steady velocity, and the chunk before it is outside
    period = PROTOTYPE.excitation_period(sign)
    v_map = vmap.velocity_grid[r, i]
    band = 1e-2 * abs(v_map) + 1e-3
    t0 = vmap.settle_time[r, i]
    t = t0 + 5 * period * np.arange(0, 40)
    traj = simulate(PROTOTYPE, phi0, sign, t)
    means = np.diff(traj.X) / np.diff(t)
    assert np.all(np.abs(means - v_map) <= band + 1e-9)
    if t0 > 0:
        t_prev = np.array([t0 - 5 * period, t0])
        prev = simulate(PROTOTYPE, phi0, sign, t_prev)
        assert abs((prev.X[1] - prev.X[0]) / (5 * period) - v_map) > band - 1e-9


def test_stick_slip_fraction_matches_trajectory(vmap):
    """Where the map records sticking (small phi0), a densely sampled steady period of the
    exact trajectory shows a body at rest for about that fraction of the time."""
    assert np.all((vmap.stuck_fraction >= 0) & (vmap.stuck_fraction <= 1))
    r = vmap.row(1)
    i = int(np.argmax(vmap.stuck_fraction[r].max(axis=1)))
    assert vmap.stuck_fraction[r, i].max() > 0
    period = PROTOTYPE.excitation_period(1)
    t = np.linspace(795 * period, 800 * period, 20001)[:-1]
    for node in (i, vmap.phi0_grid.size - 1):  # the most sticky node, and phi0 = pi
        traj = simulate(PROTOTYPE, float(vmap.phi0_grid[node]), 1, t)
        frac = np.array([(traj.mode1 == 0).mean(), (traj.mode2 == 0).mean()])
        np.testing.assert_allclose(frac, vmap.stuck_fraction[r, node], atol=2e-3)


@pytest.mark.parametrize("sign", [1, -1])
def test_other_initial_state_reaches_the_same_steady_motion(vmap, sign):
    """Started moving backwards fast with a compressed spring, at another rotor phase, the
    exact ODE settles on the velocity the map has from rest."""
    i = nearest_node(vmap, math.pi / 2)
    phi0 = float(vmap.phi0_grid[i])
    nu = PROTOTYPE.rotor_speed(sign)
    state0 = make_state(
        PROTOTYPE, x1=3.0, x2=-3.0, v1=-4.0, v2=-2.0, phi1=1.0, phi2=1.0 + phi0, rotor_speeds=(nu, nu)
    )
    period = PROTOTYPE.excitation_period(sign)
    t = np.array([760 * period, 800 * period])
    traj = simulate(PROTOTYPE, phi0, sign, t, state0=state0)
    v = (traj.X[1] - traj.X[0]) / (t[1] - t[0])
    assert v == pytest.approx(vmap.velocity_grid[vmap.row(sign), i], rel=2e-5, abs=2e-6)
    assert vmap.unique.shape == vmap.velocity_grid.shape
    assert vmap.velocity_alt.shape == (2, len(em.ALT_STARTS), vmap.phi0_grid.size)


# ============================================================================ interpolation
@pytest.mark.parametrize("sign", [1, -1])
def test_interpolation_exact_at_nodes(vmap, sign):
    r = vmap.row(sign)
    np.testing.assert_allclose(
        vmap.velocity(vmap.phi0_grid, sign), vmap.velocity_grid[r], rtol=1e-14, atol=1e-14
    )
    np.testing.assert_allclose(
        vmap.amplitude(vmap.phi0_grid, sign), vmap.amplitude_grid[r], rtol=1e-14, atol=1e-14
    )
    assert isinstance(vmap.velocity(1.0, sign), float)


def test_interpolation_between_nodes_is_accurate(vmap):
    """Midpoints between nodes, against fresh simulations (interpolation error budget)."""
    for sign, phi in (
        (1, 0.5 * (vmap.phi0_grid[120] + vmap.phi0_grid[121])),
        (-1, 0.5 * (vmap.phi0_grid[30] + vmap.phi0_grid[31])),
    ):
        v_ref, _ = steady_from_rest(PROTOTYPE, phi, sign)
        assert vmap.velocity(phi, sign) == pytest.approx(v_ref, abs=5e-4)


def test_vectorized_broadcasting(vmap):
    phi = np.array([0.3, 1.0, 2.0])
    signs = np.array([1, -1, 1])
    out = vmap.velocity(phi, signs)
    assert out.shape == (3,)
    for k in range(3):
        assert out[k] == vmap.velocity(phi[k], int(signs[k]))
    assert vmap.velocity(np.ones((2, 2)), -1).shape == (2, 2)


def test_extremes_are_node_values(vmap):
    assert vmap.v_max == vmap.velocity_grid.max()
    assert vmap.v_min == vmap.velocity_grid.min()
    fine = np.linspace(0, math.pi, 5001)
    for s in (1, -1):
        v = vmap.velocity(fine, s)
        assert v.max() <= vmap.v_max + 1e-12 and v.min() >= vmap.v_min - 1e-12


# ============================================================================ symmetry
@given(phi=st.floats(0.0, math.pi), k=st.integers(-3, 3), sign=st.sampled_from([1, -1]))
@settings(max_examples=60, deadline=None)
def test_phase_symmetry_and_periodicity(vmap, phi, k, sign):
    v = vmap.velocity(phi, sign)
    assert vmap.velocity(phi + 2 * math.pi * k, sign) == pytest.approx(v, abs=1e-9)
    assert vmap.velocity(2 * math.pi - phi, sign) == pytest.approx(v, abs=1e-9)
    assert vmap.velocity(-phi, sign) == pytest.approx(v, abs=1e-9)
    assert vmap.amplitude(-phi + 2 * math.pi * k, sign) == pytest.approx(vmap.amplitude(phi, sign), abs=1e-9)


def test_reduce_phase_shift():
    out = em.reduce_phase_shift([0.0, math.pi, 1.0, -1.0, 2 * math.pi - 1.0, 2 * math.pi + 1.0, 7 * math.pi])
    np.testing.assert_allclose(out, [0.0, math.pi, 1.0, 1.0, 1.0, 1.0, math.pi], atol=1e-12)
    assert np.all((out >= 0) & (out <= math.pi))


@pytest.mark.parametrize("sign", [1, -1])
def test_symmetry_holds_for_the_exact_ode(vmap, sign):
    """phi0 and 2 pi - phi0 (bodies relabelled) give the same steady velocity from rest."""
    phi = float(vmap.phi0_grid[nearest_node(vmap, math.pi / 2)])
    v_ref, _ = steady_from_rest(PROTOTYPE, 2 * math.pi - phi, sign)
    assert vmap.velocity(2 * math.pi - phi, sign) == pytest.approx(v_ref, rel=2e-5, abs=2e-6)


# ============================================================================ inverse
def reachable(vmap):
    return st.floats(vmap.v_min, vmap.v_max, allow_nan=False)


@given(data=st.data())
@settings(max_examples=200, deadline=None)
def test_inverse_round_trip(vmap, data):
    v = data.draw(reachable(vmap))
    c = vmap.controls_for(v)
    assert isinstance(c, Controls)
    assert isinstance(c.phi0, float) and isinstance(c.detuning_sign, int)
    assert c.saturated is False
    assert 0.0 <= c.phi0 <= math.pi and c.detuning_sign in (1, -1)
    assert vmap.velocity(c.phi0, c.detuning_sign) == pytest.approx(v, abs=1e-12)


@given(vs=st.lists(st.floats(-10, 10, allow_nan=False), min_size=1, max_size=30))
@settings(max_examples=50, deadline=None)
def test_inverse_vectorized_matches_scalar(vmap, vs):
    arr = np.array(vs)
    c = vmap.controls_for(arr)
    assert c.phi0.shape == arr.shape and c.detuning_sign.shape == arr.shape
    assert c.saturated.dtype == bool
    for k, v in enumerate(vs):
        ck = vmap.controls_for(v)
        assert (c.phi0[k], c.detuning_sign[k], c.saturated[k]) == (ck.phi0, ck.detuning_sign, ck.saturated)
    inside = ~c.saturated
    np.testing.assert_allclose(
        vmap.velocity(c.phi0[inside], c.detuning_sign[inside]), arr[inside], atol=1e-12
    )


def test_inverse_uses_the_primary_monotone_part(vmap):
    """Targets in the primary part of a branch are inverted on it; >= 0 prefers the branch
    that reaches the largest velocity."""
    forward = 1 if vmap.velocity(math.pi, 1) > vmap.velocity(math.pi, -1) else -1
    (lo, hi), (v_lo, v_hi) = vmap.monotone_part(forward)
    assert hi == math.pi
    targets = np.linspace(max(v_lo, 0.0), v_hi, 101)
    c = vmap.controls_for(targets)
    assert np.all(c.detuning_sign == forward)
    assert np.all(c.phi0 >= lo - 1e-15)
    assert np.all(np.diff(c.phi0) * np.sign(v_hi - v_lo) > 0)  # monotone inverse
    backward = -forward
    (lo_b, _), (vb_lo, vb_hi) = vmap.monotone_part(backward)
    tb = np.linspace(vb_lo, min(vb_hi, 0.0) - 1e-9, 101)
    cb = vmap.controls_for(tb)
    assert np.all(cb.detuning_sign == backward) and np.all(cb.phi0 >= lo_b - 1e-15)


def test_monotone_part_is_monotone(vmap):
    for s in (1, -1):
        (lo, hi), (v_lo, v_hi) = vmap.monotone_part(s)
        phi = np.linspace(lo, hi, 3001)
        d = np.diff(vmap.velocity(phi, s))
        assert np.all(d > 0) or np.all(d < 0)
        assert vmap.velocity(hi, s) in (v_lo, v_hi)


def test_saturation(vmap):
    c = vmap.controls_for([vmap.v_max + 1.0, vmap.v_min - 1.0, vmap.v_max, vmap.v_min, 0.0])
    np.testing.assert_array_equal(c.saturated, [True, True, False, False, False])
    v = vmap.velocity(c.phi0, c.detuning_sign)
    np.testing.assert_allclose(v, [vmap.v_max, vmap.v_min, vmap.v_max, vmap.v_min, 0.0], atol=1e-12)
    assert vmap.controls_for(1e6).saturated is True


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_invalid_target(vmap, bad):
    with pytest.raises(ValueError, match="v_target.*(nan|inf)"):
        vmap.controls_for(bad)
    with pytest.raises(ValueError, match="(nan|inf)"):
        vmap.controls_for([1.0, bad])


@pytest.mark.parametrize("bad", [0, 2, 0.5, "x", None])
def test_invalid_sign(vmap, bad):
    with pytest.raises(ValueError, match="detuning_sign"):
        vmap.velocity(1.0, bad)


def test_invalid_sign_array_and_phase(vmap):
    with pytest.raises(ValueError, match="detuning_sign.*0"):
        vmap.velocity([1.0, 2.0], np.array([1, 0]))
    with pytest.raises(ValueError, match="phi0.*nan"):
        vmap.velocity(float("nan"), 1)
    with pytest.raises(ValueError, match="phi0"):
        vmap.amplitude([0.0, float("inf")], -1)


# ============================================================================ file format
def test_save_load_round_trip(vmap, tmp_path):
    path = tmp_path / "m.npz"
    vmap.save(path)
    back = em.load_velocity_map(path)
    for name in (
        "phi0_grid",
        "velocity_grid",
        "amplitude_grid",
        "settle_time",
        "converged",
        "unique",
        "velocity_alt",
        "stuck_fraction",
    ):
        np.testing.assert_array_equal(getattr(back, name), getattr(vmap, name))
    assert back.meta == vmap.meta and back.params == vmap.params
    with np.load(path, allow_pickle=False) as z:
        assert json.loads(str(z["meta"]))["format_version"] == em.FORMAT_VERSION
        assert z["signs"].tolist() == list(em.SIGNS)


def test_load_rejects_bad_files(vmap, tmp_path):
    garbage = tmp_path / "g.npz"
    garbage.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a valid exact map file"):
        em.load_velocity_map(garbage)
    path = tmp_path / "m.npz"
    vmap.save(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta["format_version"] = 999
    np.savez(tmp_path / "v.npz", **{**arrays, "meta": np.array(json.dumps(meta))})
    with pytest.raises(ValueError, match="format version"):
        em.load_velocity_map(tmp_path / "v.npz")
    np.savez(tmp_path / "s.npz", **{k: a for k, a in arrays.items() if k != "velocity"})
    with pytest.raises(ValueError, match="missing"):
        em.load_velocity_map(tmp_path / "s.npz")


def test_grid_validation():
    with pytest.raises(ValueError, match="span"):
        em.exact_velocity_map(PROTOTYPE, grid=[0.1, 1.0, math.pi])
    with pytest.raises(ValueError, match="increasing"):
        em.exact_velocity_map(PROTOTYPE, grid=[0.0, 2.0, 1.0, math.pi])
    with pytest.raises(ValueError, match="n_phi"):
        em.exact_velocity_map(PROTOTYPE, n_phi=2)
    with pytest.raises(ValueError, match="either"):
        em.exact_velocity_map(PROTOTYPE, n_phi=5, grid=[0.0, 1.0, math.pi])


# ============================================================================ caches
OTHER = PROTOTYPE.replace(delta=1.5)
FAST = em.MapSettings(rtol=1e-4, atol=1e-6, check_uniqueness=False)


@pytest.fixture
def cache_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("VIBROBOT_CACHE_DIR", str(tmp_path))
    em.clear_memory_cache()
    yield tmp_path
    em.clear_memory_cache()


def cache_files(directory):
    return sorted((directory / "exact_map").glob("*.npz"))


def test_non_prototype_map_computes_and_caches(cache_tmp, monkeypatch):
    m1 = em.exact_velocity_map(OTHER, n_phi=7, settings=FAST)
    assert m1.params == OTHER and m1.phi0_grid.size == 7
    assert m1.converged.all()
    files = cache_files(cache_tmp)
    assert len(files) == 1
    # the file is named by the public naming contract (as `vibrobot map` names its files)
    key = em.map_key(OTHER, em.resolve_grid(n_phi=7), FAST)
    assert m1.meta["key"] == key and files == [em.cache_file_path(key, cache_tmp)]
    # independent check of one node with the core
    v_ref, _ = steady_from_rest(OTHER, m1.phi0_grid[5], -1)
    assert m1.velocity_grid[1, 5] == pytest.approx(v_ref, rel=1e-3, abs=1e-4)
    # memory cache
    assert em.exact_velocity_map(OTHER, n_phi=7, settings=FAST) is m1

    # disk cache: no recomputation
    def boom(*args, **kwargs):
        raise AssertionError("recomputed although a valid cache file exists")

    em.clear_memory_cache()
    monkeypatch.setattr(em.cache, "compute_velocity_map", boom)  # where exact_velocity_map calls it
    m2 = em.exact_velocity_map(OTHER, n_phi=7, settings=FAST)
    np.testing.assert_array_equal(m2.velocity_grid, m1.velocity_grid)
    # a different grid is a different key
    with pytest.raises(AssertionError, match="recomputed"):
        em.exact_velocity_map(OTHER, n_phi=9, settings=FAST)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "other_map"])
def test_corrupt_cache_file_is_recomputed(cache_tmp, damage):
    m1 = em.exact_velocity_map(OTHER, n_phi=5, settings=FAST)
    (path,) = cache_files(cache_tmp)
    if damage == "garbage":
        path.write_bytes(b"\x00garbage\xff" * 10)
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    else:  # a valid map file, but for other parameters
        em.compute_velocity_map(PROTOTYPE, n_phi=5, settings=FAST).save(path)
    em.clear_memory_cache()
    with pytest.warns(RuntimeWarning, match="recomputing"):
        m2 = em.exact_velocity_map(OTHER, n_phi=5, settings=FAST)
    np.testing.assert_array_equal(m2.velocity_grid, m1.velocity_grid)
    back = em.load_velocity_map(path)  # overwritten with a valid file
    assert back.params == OTHER


def test_non_convergence_is_flagged(cache_tmp):
    short = em.MapSettings(chunk_periods=5, max_periods=30, check_uniqueness=False)
    with pytest.warns(RuntimeWarning, match="did not reach a steady state"):
        m = em.compute_velocity_map(OTHER, n_phi=3, settings=short)
    r = m.row(1)
    assert not m.converged[r, -1] and math.isnan(m.converge_time[r, -1])
    assert m.residual[r, -1] > m.tolerance[r, -1]


def test_uniqueness_check_runs_alternative_starts(cache_tmp):
    m = em.exact_velocity_map(OTHER, n_phi=4, settings=em.MapSettings(rtol=1e-4, atol=1e-6))
    assert m.velocity_alt.shape == (2, len(em.ALT_STARTS), 4)
    assert m.converged_alt.shape == m.velocity_alt.shape
    agree = np.all(
        np.abs(m.velocity_alt - m.velocity_grid[:, None, :]) <= 10 * m.tolerance[:, None, :], axis=1
    )
    np.testing.assert_array_equal(m.unique, agree & m.converged_alt.all(axis=1))


def test_cache_dir_resolution(monkeypatch, tmp_path):
    monkeypatch.delenv("VIBROBOT_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert em.cache_dir() == tmp_path / "vibrobot"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert em.cache_dir().parts[-2:] == (".cache", "vibrobot")
