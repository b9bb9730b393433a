"""Print the numbers quoted in ``docs/averaged_model.md``, section "A corrected averaged model".

* what each correction contributes at a few phase shifts (prototype);
* the worst errors of the corrected model against the exact plant at the nominal plant and the
  16 corners of the randomisation box (``tests/data/corrected_reference.json``, written by
  ``scripts/make_corrected_reference.py``), next to the paper's model;
* the same for the multi-harmonic refinement (:mod:`vibrobot_env.harmonic_balance`);
* the cost per evaluation.

Usage: ``python scripts/corrected_model_report.py`` (about a minute).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.optimize import fsolve

from vibrobot_env import VibroParams
from vibrobot_env.averaged import steady_velocity
from vibrobot_env.averaged_corrected import (
    corrected_branch,
    corrected_controls_for_velocity,
    corrected_rhs_cartesian,
    corrected_steady_state,
    corrected_steady_velocity,
    drift_velocity,
)
from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.harmonic_balance import harmonic_balance_steady_state

REFERENCE = Path(__file__).resolve().parents[1] / "tests" / "data" / "corrected_reference.json"


def steady_with(params: VibroParams, phi0: float, sign: int, **switches: bool) -> float:
    """Steady velocity with some corrections switched off (fsolve from the full model's state)."""
    st = corrected_steady_state(params, phi0, sign)
    x0 = [st.velocity, st.amplitude * math.cos(st.psi), st.amplitude * math.sin(st.psi)]
    x, _, ier, _msg = fsolve(
        lambda x: corrected_rhs_cartesian(params, x, phi0, sign, **switches), x0, full_output=True, xtol=1e-13
    )
    return float(x[0]) if ier == 1 else math.nan


def breakdown() -> None:
    p = VibroParams.prototype()
    m = exact_velocity_map()
    print("## What each correction contributes (prototype, steady V)\n")
    print("| phi0 | sign | paper (19)-(21) | + true nu only | + ripple only | corrected (both) | exact map |")
    print("|---|---|---|---|---|---|---|")
    for phi0 in (0.57, 1.67, math.pi):
        for sign in (1, -1):
            row = [
                steady_velocity(p, phi0, sign),
                steady_with(p, phi0, sign, rotor_ripple=False),
                steady_with(p, phi0, sign, true_rotor_speed=False),
                corrected_steady_state(p, phi0, sign).velocity,
                float(m.velocity(phi0, sign)),
            ]
            print(f"| {phi0:.2f} | {sign:+d} | " + " | ".join(f"{v:+.3f}" for v in row) + " |")
    for sign in (1, -1):
        print(
            f"\ndrift at phi0 = 0, sign {sign:+d}: corrected {drift_velocity(p, sign):.3f}, "
            f"exact {float(m.velocity(0.0, sign)):.3f}, paper 0"
        )


def worst_errors() -> None:
    ref = json.loads(REFERENCE.read_text())["plants"]
    print("\n## Worst errors against the exact plant, phi0 in [0.3, pi], both signs\n")
    print(
        "| plant | v_top | max dV/v_top corrected | paper | max da/a (phi0 >= 0.5) | max da/a (all) "
        "| phi0 from which da/a <= 5 % | max dpsi [rad] | nodes without regular state |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, e in ref.items():
        p = VibroParams(**e["params"])
        phis = np.array(e["phi0"])
        top = max(abs(v) for s in ("+1", "-1") for v in e[s]["velocity"])
        dv = dp = dpsi = da5 = da = 0.0
        first_ok = 0.0
        missing = []
        for s in ("+1", "-1"):
            sign = int(s)
            out = []
            for f in phis:
                try:
                    st = corrected_steady_state(p, float(f), sign)
                    out.append((st.velocity, st.amplitude, st.psi))
                except ValueError:
                    out.append((math.nan,) * 3)
                    missing.append(f"{s}: {f:.2f}")
            V, a, psi = np.array(out).T
            ve = np.array(e[s]["velocity"])
            rel = np.abs(a / np.array(e[s]["amplitude"]) - 1.0)
            dv = max(dv, float(np.nanmax(np.abs(V - ve))) / top)
            pv = np.array([steady_velocity(p, float(f), sign) for f in phis])
            dp = max(dp, float(np.max(np.abs(pv - ve))) / top)
            da5 = max(da5, float(np.nanmax(rel[phis >= 0.5])))
            da = max(da, float(np.nanmax(rel)))
            bad = np.flatnonzero(~(rel <= 0.05))
            first_ok = max(first_ok, float(phis[bad.max() + 1]) if bad.size else float(phis[0]))
            dpsi = max(dpsi, float(np.nanmax(np.abs(np.angle(np.exp(1j * (psi - np.array(e[s]["psi"]))))))))
        label = name.replace("corner ", "")
        print(
            f"| {label} | {top:.3f} | {dv:.4f} | {dp:.3f} | {100 * da5:.1f} % | {100 * da:.1f} % | "
            f"{first_ok:.2f} | {dpsi:.3f} | {', '.join(missing) or '-'} |"
        )


def harmonic_balance_errors() -> None:
    ref = json.loads(REFERENCE.read_text())["plants"]
    print("\n## Multi-harmonic balance (5 harmonics), worst errors over all 17 plants\n")
    dv = da = dpsi = 0.0
    skipped = 0
    for e in ref.values():
        p = VibroParams(**e["params"])
        top = max(abs(v) for s in ("+1", "-1") for v in e[s]["velocity"])
        for s in ("+1", "-1"):
            for k, f in enumerate(e["phi0"]):
                try:
                    hb = harmonic_balance_steady_state(p, f, int(s))
                except ValueError:
                    skipped += 1
                    continue
                dv = max(dv, abs(hb.velocity - e[s]["velocity"][k]) / top)
                da = max(da, abs(hb.amplitude / e[s]["amplitude"][k] - 1.0))
                dpsi = max(dpsi, abs(float(np.angle(np.exp(1j * (hb.psi - e[s]["psi"][k]))))))
    print(
        f"max dV/v_top {dv:.4f}, max da/a {100 * da:.1f} %, max dpsi {dpsi:.4f} rad; "
        f"{skipped} nodes without a stick-free steady state"
    )


def cost() -> None:
    p = VibroParams.prototype()
    print("\n## Cost per evaluation (this machine, one core)\n")
    x = np.array([1.0, 0.3, 2.0])
    n = 5000
    t = time.perf_counter()
    for _ in range(n):
        corrected_rhs_cartesian(p, x, 1.0, 1)
    print(f"corrected_rhs_cartesian, one state: {1e6 * (time.perf_counter() - t) / n:.0f} us")
    xs = np.random.default_rng(0).normal(size=(3, 1000))
    t = time.perf_counter()
    for _ in range(50):
        corrected_rhs_cartesian(p, xs, 1.0, 1)
    print(f"corrected_rhs_cartesian, 1000 states batched: {1e3 * (time.perf_counter() - t) / 50:.2f} ms")
    t = time.perf_counter()
    corrected_branch(p.replace(delta=1.0001))
    print(f"corrected_branch (table, once per params): {time.perf_counter() - t:.2f} s")
    t = time.perf_counter()
    for k in range(200):
        corrected_steady_state(p, 0.5 + 0.01 * k, 1)
    print(f"corrected_steady_state: {1e3 * (time.perf_counter() - t) / 200:.2f} ms")
    phis = np.linspace(0.3, math.pi, 100)
    t = time.perf_counter()
    for _ in range(200):
        corrected_steady_velocity(p, phis, 1)
    print(f"corrected_steady_velocity, 100 phase shifts: {1e3 * (time.perf_counter() - t) / 200:.2f} ms")
    t = time.perf_counter()
    for k in range(20):
        harmonic_balance_steady_state(p, 0.5 + 0.1 * k, 1)
    print(f"harmonic_balance_steady_state (5 harmonics): {1e3 * (time.perf_counter() - t) / 20:.0f} ms")
    t = time.perf_counter()
    for _ in range(50):
        corrected_controls_for_velocity(p, 1.234)
    print(f"corrected_controls_for_velocity, one target: {1e3 * (time.perf_counter() - t) / 50:.2f} ms")


if __name__ == "__main__":
    breakdown()
    worst_errors()
    harmonic_balance_errors()
    cost()
