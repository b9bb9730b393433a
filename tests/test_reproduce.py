"""Tests of ``vibrobot reproduce`` (vibrobot_env.paper, vibrobot_cli.reproduce).

The command is run once, with its default settings (the real output), into a temporary folder.
Expected values are the paper's printed numbers (typed in below from section 4), compared with
tolerances derived from how the paper obtained them; other checks are independent
re-computations (a root solve of eq. (31), an exact ``advance`` over the reported window).
The table of the three velocity models (issue 23: the paper's averaged model, the corrected
one, the exact map) is recomputed through the models' public functions, and the committed
``docs/reproduce/`` must be what the command writes.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import PROTOTYPE as P
from conftest import ROOT
from scipy.optimize import brentq

from vibrobot_cli.main import main
from vibrobot_env.averaged import steady_state
from vibrobot_env.averaged_corrected import corrected_steady_state
from vibrobot_env.dynamics import advance, rest_state
from vibrobot_env.envs import plant_scales
from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.paper import steady_onset

COMMITTED = ROOT / "docs" / "reproduce"
SQ2 = math.sqrt(2.0)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

#: Section 4 of the paper, as printed: key -> value.
PAPER = {
    "eq36.eps": 0.052,
    "eq36.alpha": 0.44,
    "eq36.beta": 4.41,
    "pi.u": 0.65,
    "pi.a": 3.1,
    "pi.V": 2.84,
    "approx.u": 0.63,
    "approx.delta": -0.10,
    "approx.a": 3.10,
    "approx.V": 2.76,
    "sim_pi.V": 3.0,
    "half_pi.u": 0.5,
    "half_pi.a": 2.2,
    "half_pi.V": 1.55,
    "sim_half_pi.V": 1.7,
}


@pytest.fixture(scope="module")
def produced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["reproduce", "--out", str(out)])
    assert rc == 0
    numbers = json.loads((out / "numbers.json").read_text(encoding="utf-8"))
    return out, buf.getvalue(), numbers


def rows(numbers):
    return {r["key"]: r for r in numbers["rows"]}


# ------------------------------------------------------------------------------ outputs
def test_writes_the_five_pngs(produced):
    out, _, _ = produced
    pngs = sorted(out.glob("*.png"))
    assert [p.name[:4] for p in pngs] == ["fig3", "fig4", "fig5", "fig6", "fig_"]
    assert pngs[-1].name == "fig_velocity_models.png"
    for p in pngs:
        data = p.read_bytes()
        assert data[:8] == PNG_SIGNATURE, p
        assert len(data) > 10_000, p  # a real labelled plot, not an empty canvas


def test_table_has_every_row_and_is_printed(produced):
    out, stdout, numbers = produced
    table = (out / "table.md").read_text(encoding="utf-8")
    header = "| quantity | paper | averaged model (this code) | exact ODE (this code) |"
    assert header in table
    body = [line for line in table.splitlines() if line.startswith("| ") and line != header]
    assert len(body) == len(PAPER)
    for row in numbers["rows"]:
        assert any(line.startswith(f"| {row['quantity']} |") for line in body), row["key"]
    assert header in stdout and "## Notes" in stdout


def test_json_rows_cover_the_paper(produced):
    _, _, numbers = produced
    r = rows(numbers)
    assert set(r) == set(PAPER)
    for key, value in PAPER.items():
        assert r[key]["paper"] == pytest.approx(value, abs=1e-12), key
    # every row has a number from this code where the model has a counterpart
    for key, row in r.items():
        assert row["exact"] is not None and math.isfinite(row["exact"]), key
        if not key.startswith("sim_"):
            assert row["averaged"] is not None and math.isfinite(row["averaged"]), key


# --------------------------------------------------------------- averaged model vs paper
def test_eq36_parameters(produced):
    r = rows(produced[2])
    # printed to 2 or 3 significant digits: half a unit of the last printed digit
    assert r["eq36.eps"]["averaged"] == pytest.approx(0.052, abs=0.0005)
    assert r["eq36.alpha"]["averaged"] == pytest.approx(0.44, abs=0.005)
    assert r["eq36.beta"]["averaged"] == pytest.approx(4.41, abs=0.005)
    assert r["eq36.beta"]["averaged"] * r["eq36.eps"]["averaged"] == pytest.approx(0.03 / 0.13, rel=1e-3)


def test_averaged_phi0_pi_vs_figures(produced):
    r = rows(produced[2])
    u, a, v = (r[f"pi.{q}"]["averaged"] for q in ("u", "a", "V"))
    # u and a are read off Figs. 3-4: +-0.025 in u and +-0.06 in a (2 significant digits plus
    # reading); V = sqrt2 a u carries both: dV = V (du/u + da/a).
    du, da = 0.025, 0.06
    assert u == pytest.approx(0.65, abs=du)
    assert a == pytest.approx(3.1, abs=da)
    assert v == pytest.approx(2.84, abs=2.84 * (du / 0.65 + da / 3.1))
    assert v == pytest.approx(SQ2 * a * u, rel=1e-12)
    # u = 0.65 itself is impossible: with gamma = 1, (25) needs u <= the root of (31)
    root = brentq(lambda x: math.asin(x) - 2 * P.alpha * math.sqrt(1 - x * x), 0.0, 1.0)
    assert u <= root + 1e-12 < 0.65


def test_averaged_approximate_system(produced):
    r = rows(produced[2])
    # computed values printed to 2 decimals: half a unit of the last digit
    assert r["approx.u"]["averaged"] == pytest.approx(0.63, abs=0.005)
    assert r["approx.delta"]["averaged"] == pytest.approx(-0.10, abs=0.005)
    assert r["approx.a"]["averaged"] == pytest.approx(3.10, abs=0.005)
    # the paper's V = sqrt2 * 0.63 * 3.10 uses the rounded u and a: propagate their rounding
    tol = SQ2 * (0.005 * 3.10 + 0.63 * 0.005)
    assert r["approx.V"]["averaged"] == pytest.approx(2.76, abs=tol)


def test_averaged_phi0_half_pi(produced):
    r = rows(produced[2])
    u, a, v = (r[f"half_pi.{q}"]["averaged"] for q in ("u", "a", "V"))
    du, da = 0.01, 0.06  # "u = 0.5" from (28); "a ~ 2.2" to 2 digits (as at phi0 = pi)
    assert u == pytest.approx(0.5, abs=du)
    assert a == pytest.approx(2.2, abs=da)
    assert v == pytest.approx(1.55, abs=1.55 * (du / 0.5 + da / 2.2))


# ------------------------------------------------------------------ exact ODE vs paper
#: The paper's simulated velocities are readings of the slope of X(t) in Figs. 5-6 ("close to
#: 3", "about 1.7"), with no stated time window or method; a slope read off a plot is uncertain
#: by several per cent, and the paper does not give the second digit for phi0 = pi at all.  We
#: accept 10 %.
SIM_RTOL = 0.10


def test_exact_close_to_3_and_about_1_7(produced):
    r = rows(produced[2])
    assert r["sim_pi.V"]["exact"] == pytest.approx(3.0, rel=SIM_RTOL)
    assert r["sim_half_pi.V"]["exact"] == pytest.approx(1.7, rel=SIM_RTOL)
    # as in the paper, the simulation is faster than the averaged theory at both phase shifts
    assert r["sim_pi.V"]["exact"] > r["pi.V"]["averaged"]
    assert r["sim_half_pi.V"]["exact"] > r["half_pi.V"]["averaged"]


@pytest.mark.parametrize("case", ["pi", "half_pi"])
def test_exact_measurement_is_steady_and_consistent(produced, case):
    ex = produced[2]["exact"][case]
    assert ex["steady"]
    assert ex["steady_periods"] >= ex["window"]
    assert ex["max_rel_deviation"] <= ex["rtol"]
    assert ex["u"] == pytest.approx(ex["velocity"] / (SQ2 * ex["amplitude"]), rel=1e-12)
    # half peak-to-peak and first harmonic measure the same amplitude to within 1 %
    assert ex["amplitude_fundamental"] == pytest.approx(ex["amplitude"], rel=0.01)
    # independent check of V: exact advance from rest to the window start, then over the window
    phi0 = ex["phi0"]
    nu = P.rotor_speed(+1)
    st = advance(P, rest_state(P, phi0, +1), (nu, nu), ex["steady_start"]).state
    res = advance(P, st, (nu, nu), ex["steady_end"] - ex["steady_start"])
    assert res.mean_velocity == pytest.approx(ex["velocity"], rel=1e-9)


# ------------------------------------------------------------------------ steady test
def teststeady_onset_on_synthetic_means():
    k = np.arange(400)
    means = 3.0 + 0.5 * np.exp(-k / 25.0) * np.cos(k / 4.0)
    onset = steady_onset(means, 20, 1e-4)
    assert onset is not None
    view = np.lib.stride_tricks.sliding_window_view(means, 20)
    spread = np.ptp(view, axis=1) / np.abs(view.mean(axis=1))
    assert np.all(spread[onset:] <= 1e-4)
    assert spread[onset - 1] > 1e-4
    # a slowly drifting sequence never becomes steady
    assert steady_onset(1.0 + 1e-4 * k, 20, 1e-4) is None


def test_short_run_reports_not_steady(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--periods", "40", "--no-figures"]) == 0
    numbers = json.loads((tmp_path / "numbers.json").read_text(encoding="utf-8"))
    assert not numbers["exact"]["pi"]["steady"]
    assert "not steady" in (tmp_path / "table.md").read_text(encoding="utf-8")
    assert not list(tmp_path.glob("*.png"))


def test_cli_default_periods_matches_library():
    from vibrobot_cli.reproduce import DEFAULT_N_PERIODS as cli_default
    from vibrobot_env.paper import DEFAULT_N_PERIODS

    assert cli_default == DEFAULT_N_PERIODS


# ------------------------------------------- three velocity models side by side (issue 23)
#: The phase shifts of the table, and the range of the worst error (issue 23).
MODEL_PHI0S = (0.2, 0.57, 1.0, 1.67, 2.2, 2.7, math.pi)
WORST_FROM = 0.3


def _paper_v(phi0: float, sign: int) -> float | None:
    try:
        return steady_state(P, phi0, sign).velocity
    except ValueError:  # below the threshold of (28): no steady motion
        return None


def test_velocity_models_rows_are_the_models(produced):
    vm = produced[2]["velocity_models"]
    vmap = exact_velocity_map(P)
    v_top = plant_scales(P).velocity  # how the env normalises velocities
    assert v_top == pytest.approx(3.122, abs=5e-4)
    assert vm["v_top"] == pytest.approx(v_top, rel=1e-12)
    got = {(r["phi0"], r["sign"]): r for r in vm["rows"]}
    assert set(got) == {(f, s) for f in MODEL_PHI0S for s in (1, -1)}
    for phi0 in MODEL_PHI0S:
        for s in (1, -1):
            r = got[(phi0, s)]
            exact = vmap.velocity(phi0, s)
            corrected = corrected_steady_state(P, phi0, s).velocity
            paper = _paper_v(phi0, s)
            assert r["exact"] == pytest.approx(exact, rel=1e-12)
            assert r["corrected"] == pytest.approx(corrected, rel=1e-9)
            assert r["corrected_error"] == pytest.approx((corrected - exact) / v_top, abs=1e-9)
            if paper is None:
                assert r["paper"] is None and r["paper_error"] is None
            else:
                assert r["paper"] == pytest.approx(paper, rel=1e-12)
                assert r["paper_error"] == pytest.approx((paper - exact) / v_top, abs=1e-12)
    # the paper's model has no steady motion at phi0 = 0.2 (its threshold is above it)
    assert got[(0.2, 1)]["paper"] is None
    # the paper's model is symmetric in the sign, the corrected one and the plant are not
    assert got[(math.pi, -1)]["paper"] == pytest.approx(-got[(math.pi, 1)]["paper"], rel=1e-12)


def test_velocity_models_worst_error_over_the_map_nodes(produced):
    vm = produced[2]["velocity_models"]
    vmap = exact_velocity_map(P)
    v_top = max(abs(vmap.v_min), abs(vmap.v_max))
    nodes = vmap.phi0_grid[vmap.phi0_grid >= WORST_FROM]
    worst = {(w["model"], w["sign"]): w for w in vm["worst"]}
    assert set(worst) == {(m, s) for m in ("paper", "corrected") for s in (1, -1)}
    for s in (1, -1):
        exact = vmap.velocity_grid[vmap.row(s)][vmap.phi0_grid >= WORST_FROM]
        for model, f in (("paper", steady_state), ("corrected", corrected_steady_state)):
            err = np.abs([f(P, float(x), s).velocity for x in nodes] - exact) / v_top
            w = worst[(model, s)]
            assert w["nodes"] == nodes.size and w["missing"] == 0
            assert w["error"] == pytest.approx(err.max(), rel=1e-9)
            assert w["phi0"] == pytest.approx(nodes[np.argmax(err)], abs=1e-12)
    overall = vm["worst_overall"]
    for model in ("paper", "corrected"):
        assert overall[model] == max(worst[(model, s)]["error"] for s in (1, -1))
    # what the correction buys (issue 23's target for the velocity is 0.03 v_top)
    assert overall["corrected"] < 0.03 < 0.1 < overall["paper"]


def test_velocity_models_table_is_written_and_printed(produced):
    out, stdout, numbers = produced
    text = (out / "velocity_models.md").read_text(encoding="utf-8")
    assert text in stdout
    header = (
        "| φ0 | Δ sign | paper's model (28)-(29) | corrected model | exact map "
        "| error, paper's model [v_top] | error, corrected model [v_top] |"
    )
    assert header in text
    for r in numbers["velocity_models"]["rows"]:
        paper = "—" if r["paper"] is None else f"{r['paper']:+.3f}"
        paper_err = "—" if r["paper_error"] is None else f"{r['paper_error']:+.4f}"
        row = (
            f"| {r['phi0']:.2f} | {r['sign']:+d} | {paper} | {r['corrected']:+.3f} | {r['exact']:+.3f} "
            f"| {paper_err} | {r['corrected_error']:+.4f} |"
        )
        assert row in text, row
    for w in numbers["velocity_models"]["worst"]:
        assert f"{w['error']:.4f}" in text


def test_readme_quotes_the_worst_errors():
    """The README's first section states what the correction buys, with the committed numbers."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    first = readme.split("## Install and use")[0]
    vm = json.loads((COMMITTED / "numbers.json").read_text(encoding="utf-8"))["velocity_models"]
    overall = vm["worst_overall"]
    assert f"v_top = {vm['v_top']:.3f}" in first
    assert f"{overall['paper']:.3f} v_top" in first
    assert f"{overall['corrected']:.4f} v_top" in first
    assert "vibrobot reproduce" in first


def _same_numbers(committed, fresh, where="numbers.json"):
    """Equal JSON documents, floats to 1e-6 (relative).  The exact runs' last bits differ between
    machines, and spreads of nearly equal period means (``max_rel_deviation``) amplify that: the
    file committed before issue 23 differed from a fresh run by 8e-9 there, by <= 5e-11
    elsewhere.  Any change of the physics or the definitions is far larger."""
    if isinstance(committed, dict):
        assert isinstance(fresh, dict) and list(committed) == list(fresh), where
        for k in committed:
            _same_numbers(committed[k], fresh[k], f"{where}/{k}")
    elif isinstance(committed, list):
        assert isinstance(fresh, list) and len(committed) == len(fresh), where
        for i, (a, b) in enumerate(zip(committed, fresh, strict=True)):
            _same_numbers(a, b, f"{where}[{i}]")
    elif isinstance(committed, float) and not isinstance(committed, bool):
        assert fresh == pytest.approx(committed, rel=1e-6, abs=1e-12), where
    else:
        assert fresh == committed, where


def test_committed_outputs_are_what_the_command_writes(produced):
    """docs/reproduce/ is ``vibrobot reproduce --out docs/reproduce`` of today's code."""
    out, _, numbers = produced
    assert sorted(p.name for p in COMMITTED.iterdir()) == sorted(p.name for p in out.iterdir())
    for name in ("table.md", "velocity_models.md"):
        assert (COMMITTED / name).read_text(encoding="utf-8") == (out / name).read_text(encoding="utf-8"), (
            name
        )
    _same_numbers(json.loads((COMMITTED / "numbers.json").read_text(encoding="utf-8")), numbers)
