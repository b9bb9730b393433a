"""The written report: ``table.md``, ``numbers.json`` and the exact-vs-averaged Markdown table.

* :func:`table_markdown` -- the section 4 table (paper / averaged model / exact ODE for every
  number of :data:`~vibrobot_env.paper.printed.PAPER`) with the notes below it: the errata of
  (29) and of the reading u = 0.65, the definitions of the exact column, and why the exact ODE
  differs from the averaged model;
* :func:`velocity_models_markdown` -- ``velocity_models.md``: the paper's model, the corrected
  model and the exact map side by side (:mod:`vibrobot_env.paper.velocity_models`);
* :func:`write_outputs` -- ``table.md``, ``velocity_models.md``, ``numbers.json``
  (:meth:`Reproduction.numbers`) and the figures of :mod:`vibrobot_env.paper.figures`;
* :func:`comparison_markdown` -- the rows of
  :func:`~vibrobot_env.paper.comparison.compare_with_averaged` as a Markdown table.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from vibrobot_env.paper.exact_runs import ExactRun
from vibrobot_env.paper.figures import write_figures
from vibrobot_env.paper.reproduction import Reproduction
from vibrobot_env.paper.velocity_models import MODELS, VelocityModels
from vibrobot_env.params import VibroParams

__all__ = ["comparison_markdown", "table_markdown", "velocity_models_markdown", "write_outputs"]


def _fmt(key: str, value: float | None) -> str:
    if value is None:
        return "—"
    digits = 4 if key.startswith("eq36.eps") else 3
    return f"{value:.{digits}f}"


def table_markdown(rep: Reproduction) -> str:
    """The Markdown table with the notes below it (the content of ``table.md``)."""
    lines = [
        *_results_table(rep),
        "",
        "## Notes",
        "",
        *_notes_averaged(rep),
        "",
        *_notes_exact(rep),
        "",
        *_notes_why_exact_differs(rep),
        "",
        *_notes_paper_simulations(rep),
        "",
        *_NOTE_EQ36,
    ]
    return "\n".join(lines) + "\n"


def _results_table(rep: Reproduction) -> list[str]:
    """Title, units and one row per number of section 4."""
    lines = [
        "# Section 4 of the paper, reproduced",
        "",
        "Prototype of eq. (36), detuning Δ = +1 (rotor speed ν = √2 + εΔ). Dimensionless units of "
        "eq. (5) (length l, time √((M+m)/c)).",
        "",
        "| quantity | paper | averaged model (this code) | exact ODE (this code) |",
        "|---|---|---|---|",
    ]
    for row in rep.rows:
        lines.append(
            f"| {row['quantity']} | {row['paper_printed']} "
            f"({row['paper_source']}) | {_fmt(row['key'], row['averaged'])} | "
            f"{_fmt(row['key'], row['exact'])} |"
        )
    return lines


def _notes_averaged(rep: Reproduction) -> list[str]:
    """The averaged column: derived vs printed (29), and the impossible u = 0.65."""
    av = rep.averaged["pi"]
    pr = rep.printed_29
    return [
        "**Averaged column.** The steady state of (25)-(27), i.e. u from (28) and a from (29) in "
        "the *derived* form (`vibrobot_env.averaged`, erratum 6 in its docstring). The printed (29) "
        f"is garbled: at the paper's u = 0.63 / 0.5 it gives a = {pr['printed_at_u_0.63']:.2f} / "
        f"{pr['printed_at_u_0.5']:.2f}, the derived form {pr['derived_at_u_0.63']:.2f} / "
        f"{pr['derived_at_u_0.5']:.2f}, the paper 3.1 / 2.2 (Fig. 4 shows both forms). The "
        'approximate-system rows are (31), (33), (35) (`approximate_steady_state`). "Eq. (3.15)" '
        "in the paper is (28) (per-section numbering).",
        "",
        "**u ≈ 0.65 at φ0 = π is a plot-reading error of the paper.** With γ = 1, (25) requires "
        f"arcsin u ≤ 2α√(1−u²), i.e. u ≤ {rep.approximate['u']:.4f} (the root of (31)); the root "
        f"of (28) is u = {av['u']:.4f}. The paper's V ≈ 2.84 inherits the error; the consistent "
        f"value is {av['velocity']:.3f}, in line with its own approximate system (2.76). The "
        "paper's approximate V = 2.76 is √2 · 0.63 · 3.10 from the *rounded* u and a "
        f"(unrounded: {rep.approximate['velocity']:.4f}).",
    ]


def _largest_stuck_fraction(rep: Reproduction) -> float:
    """The largest fraction of the steady motion a body spends stuck, over both cases."""
    ep, eh = rep.exact["pi"], rep.exact["half_pi"]
    return max(max(ep.stuck_fraction), max(eh.stuck_fraction))


def _steady_window(run: ExactRun) -> str:
    """Where a run was steady, or that it was not."""
    if not run.steady:
        return f"**not steady** within t ≤ {run.steady_end:.0f} (mean of the last {run.window} periods shown)"
    return (
        f"steady from t = {run.steady_start:.1f} (period {round(run.steady_start / run.period)}) "
        f"to {run.steady_end:.1f}, {run.steady_periods} periods; period means within "
        f"{run.max_rel_deviation:.1e} (relative) of V"
    )


def _notes_exact(rep: Reproduction) -> list[str]:
    """The exact column: how it is measured, the steady windows, contact statistics."""
    ep, eh = rep.exact["pi"], rep.exact["half_pi"]
    stuck = _largest_stuck_fraction(rep)
    return [
        "**Exact column.** Eqs. (6)-(8) with the full Coulomb law (stick-slip allowed, no "
        "smoothing), from rest (x = ẋ = 0, φ1(0) = 0, φ2(0) = φ0), Δ = +1, "
        f"{len(ep.period_mean)} excitation periods 2π/ν = {ep.period:.4f} (t ≤ {ep.steady_end:.0f}). "
        "V = mean velocity of X = (x1+x2)/2 over the steady window. *Steady*: every window of "
        f"{ep.window} consecutive period means has spread ≤ {ep.rtol:g} × |mean| from the window "
        "start to the end of the run. a = half the peak-to-peak of the half spring deflection "
        f"(x2−x1)/2 over the last {ep.window} periods; u = V/(√2 a); δ = ψ − π/2 with ψ the phase "
        "of the first harmonic of (x2−x1)/2 relative to the mean rotor phase (eqs. 12, 18, 30). "
        "The approximate-system rows repeat the exact φ0 = π values (same physical quantities).",
        f"- φ0 = π: {_steady_window(ep)}; within 1 % of V from t = {ep.settle_time:.0f}.",
        f"- φ0 = π/2: {_steady_window(eh)}; within 1 % of V from t = {eh.settle_time:.0f}.",
        f"- Steady motion: {ep.switches_per_period:g} / {eh.switches_per_period:g} contact switches "
        f"per period, largest stuck fraction of a body {stuck:.2g}. "
        f"First-harmonic amplitude of (x2−x1)/2: {ep.amplitude_fundamental:.3f} / "
        f"{eh.amplitude_fundamental:.3f} (≈ the half peak-to-peak: the deflection is nearly "
        f"harmonic). Ripple of X' (half peak-to-peak): {ep.velocity_ripple:.3f} / "
        f"{eh.velocity_ripple:.3f} (the rotor forces on X cancel at φ0 = π).",
    ]


def _notes_why_exact_differs(rep: Reproduction) -> list[str]:
    """The rotor speed nu^2 != 2, the size of eps beta, and sticking."""
    p = rep.params
    nu = p.rotor_speed(+1)
    nc = rep.nu_corrected
    stuck = _largest_stuck_fraction(rep)
    return [
        "**Why the exact ODE differs from the averaged model** (`vibrobot_env.averaged`, "
        '"Limits of the theory"):',
        "- First-order averaging sets ν² = 2, but the rotors turn at ν = √2 + εΔ, "
        f"ν² = 2 + 2√2εΔ + ε²Δ² = {nu * nu:.4f}: {100 * (nu * nu / 2 - 1):+.1f} % rotor forcing "
        f"εβν² and normal-force modulation αν² for Δ = +1 "
        f"({100 * (p.rotor_speed(-1) ** 2 / 2 - 1):+.1f} % for Δ = −1). "
        f"Re-evaluating (28)-(29) with αν²/2, βν²/2 (a diagnostic) gives u, a, V = "
        f"{nc['pi']['u']:.3f}, {nc['pi']['a']:.3f}, {nc['pi']['velocity']:.3f} (φ0 = π) and "
        f"{nc['half_pi']['u']:.3f}, {nc['half_pi']['a']:.3f}, {nc['half_pi']['velocity']:.3f} "
        "(φ0 = π/2), most of the gap to the exact values. This is also why the exact motion is "
        "not symmetric under Δ → −Δ although (28)-(29) are.",
        f"- εβ = m/(M+m) = {p.mass_ratio:.3f} is assumed O(ε) (= {p.eps:.3f}) by the first-order "
        f"theory but is {p.mass_ratio / p.eps:.1f} ε: neglected higher-order terms of size "
        f"(εβ)² ≈ {p.mass_ratio**2:.2f} are not small, and the non-resonant rotor-frequency "
        "response (the ripple above) is ignored.",
        "- Sticking, which the averaged model ignores, does not occur in the steady exact motion "
        "here (see above), so it is not the cause."
        if stuck == 0.0
        else f"- Sticking, which the averaged model ignores: the steady exact motion is stuck a "
        f"fraction {stuck:.2g} of the time.",
    ]


def _notes_paper_simulations(rep: Reproduction) -> list[str]:
    """The paper's "close to 3" and "about 1.7" against the steady exact velocities."""
    ep, eh = rep.exact["pi"], rep.exact["half_pi"]
    rd = rep.exact_rounded
    rd_change = max(abs(rd["pi"] / ep.velocity - 1.0), abs(rd["half_pi"] / eh.velocity - 1.0))
    return [
        '**The paper\'s simulated values ("close to 3", "about 1.7").** The steady exact slopes '
        f"are {ep.velocity:.3f} ({100 * (ep.velocity / 3.0 - 1):+.0f} %) and {eh.velocity:.3f} "
        f"({100 * (eh.velocity / 1.7 - 1):+.0f} %); the latter is outside what rounds to 1.7. The "
        "paper does not say over which time it read the slope of X(t) in Figs. 5-6. The chord "
        f"X(t_end)/t_end from rest, which includes the start-up, is {ep.chord_velocity:.3f} / "
        f"{eh.chord_velocity:.3f} at t_end = {ep.steady_end:.0f}: one possible reading, not a "
        "claim. Rounding the parameters to the printed 0.052 / 0.44 / 4.41 changes the exact "
        f"steady V by at most {100 * rd_change:.1f} % ({rd['pi']:.3f} / {rd['half_pi']:.3f}).",
    ]


_NOTE_EQ36 = [
    "**Eq. (36).** ε, α, β follow from (5) with ω = 25 1/s read as the frequency scale "
    "√(c/(M+m)) (c = (M+m)ω², see `vibrobot_env.params`); the code uses the unrounded values "
    "in both columns.",
]


_MODEL_LABELS = {"paper": "paper's model (28)-(29)", "corrected": "corrected model"}


def _signed(value: float | None, digits: int) -> str:
    return "—" if value is None else f"{value:+.{digits}f}"


def velocity_models_markdown(vm: VelocityModels) -> str:
    """The three velocity models side by side, with the worst errors (``velocity_models.md``)."""
    plant = "the prototype of eq. (36)" if vm.params == VibroParams.prototype() else f"`{vm.params!r}`"
    lines = [
        "# The paper's model, the corrected model and the exact map",
        "",
        f"Steady velocity V (l per time unit) at {plant}, both detuning signs. "
        "Errors are (model − exact) / v_top, with v_top = "
        f"{vm.v_top:.3f} the exact map's top speed (`vibrobot_env.envs.plant_scales(p).velocity`, "
        "the environment's velocity scale).",
        "",
        "| φ0 | Δ sign | paper's model (28)-(29) | corrected model | exact map "
        "| error, paper's model [v_top] | error, corrected model [v_top] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in vm.rows:
        lines.append(
            f"| {r['phi0']:.2f} | {r['sign']:+d} | "
            + " | ".join(_signed(r[m], 3) for m in MODELS)
            + f" | {r['exact']:+.3f} | "
            + " | ".join(_signed(r[f"{m}_error"], 4) for m in MODELS)
            + " |"
        )
    nodes = vm.worst[0]["nodes"]
    overall = vm.worst_overall
    lines += [
        "",
        f"**Worst error over φ0 ∈ [{vm.worst_from:g}, π]**, max |model − exact| / v_top over the exact "
        f"map's {nodes} nodes there (each model solved at each node, no interpolation):",
        "",
        "| model | Δ sign +1 | Δ sign −1 | both signs |",
        "|---|---|---|---|",
    ]
    for m in MODELS:
        cells = []
        for s in (1, -1):
            w = next(w for w in vm.worst if w["model"] == m and w["sign"] == s)
            where = "" if w["error"] is None else f" (φ0 = {w['phi0']:.3f})"
            missing = f", no steady state at {w['missing']} nodes" if w["missing"] else ""
            err = "—" if w["error"] is None else f"{w['error']:.4f}"
            cells.append(f"{err}{where}{missing}")
        both = overall[m]
        both_text = "—" if both is None else f"**{both:.{3 if m == 'paper' else 4}f}**"
        lines.append(f"| {_MODEL_LABELS[m]} | {cells[0]} | {cells[1]} | {both_text} |")
    lines += [
        "",
        "**Columns.** *Paper's model*: the steady state of (28)-(29) (`vibrobot_env.averaged.steady_state`), "
        "the averaged column of `table.md`; symmetric under Δ → −Δ, and without motion below its "
        "threshold (—). *Corrected model*: `vibrobot_env.averaged_corrected.corrected_steady_state` "
        "(true rotor speed, mass ratio εβ of any size, the rotor-frequency ripple; "
        '`docs/averaged_model.md`, "A corrected averaged model"): nothing in it is fitted to or runs '
        "the exact plant. *Exact map*: the exact ODE's measured steady velocity, "
        "`exact_velocity_map(p).velocity(phi0, sign)` (PCHIP between its nodes, exact at them). "
        "At small φ0 the bodies stick and slip (`docs/paper_reproduction.md`), which neither "
        f"averaged model describes: the worst error leaves out φ0 < {vm.worst_from:g}. Figure: "
        "`fig_velocity_models.png`.",
    ]
    return "\n".join(lines) + "\n"


def write_outputs(rep: Reproduction, out: Path, figures: bool = True) -> dict[str, Path]:
    """Write ``table.md``, ``velocity_models.md``, ``numbers.json`` and (if ``figures``) the
    PNGs into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    table = out / "table.md"
    table.write_text(table_markdown(rep), encoding="utf-8")
    models = out / "velocity_models.md"
    models.write_text(velocity_models_markdown(rep.velocity_models), encoding="utf-8")
    numbers = out / "numbers.json"
    numbers.write_text(json.dumps(rep.numbers(), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    paths = {"table": table, "velocity_models": models, "numbers": numbers}
    if figures:
        for path in write_figures(rep, out):
            paths[path.stem] = path
    return paths


def _phi_label(phi: float) -> str:
    """A phase shift as a short multiple of pi ("π/4") where it is one, else 4 decimals."""
    frac = phi / math.pi
    for num, den in ((0, 1), (1, 6), (1, 4), (1, 3), (1, 2), (2, 3), (3, 4), (5, 6), (1, 1)):
        if abs(frac - num / den) < 1e-12:
            if num == 0:
                return "0"
            top = "π" if num == 1 else f"{num}π"
            return top if den == 1 else f"{top}/{den}"
    return f"{phi:.4f}"


def comparison_markdown(rows: list[dict[str, float]]) -> str:
    """Format :func:`compare_with_averaged` rows as a Markdown table (relative errors are
    ``(averaged - exact) / exact``)."""

    def num(x: float, fmt: str, unit: str = "") -> str:
        return "—" if not math.isfinite(x) else format(x, fmt) + unit

    lines = [
        "| φ0 | Δ sign | V exact | V averaged | rel. error V | a exact | a averaged | rel. error a |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {_phi_label(r['phi0'])} | {r['sign']:+d} | {num(r['v_exact'], '.3f')} "
            f"| {num(r['v_averaged'], '.3f')} | {num(100 * r['v_rel_error'], '+.1f', ' %')} "
            f"| {num(r['a_exact'], '.3f')} | {num(r['a_averaged'], '.3f')} "
            f"| {num(100 * r['a_rel_error'], '+.1f', ' %')} |"
        )
    return "\n".join(lines)
