"""The figures: the paper's Figs. 3-6 recomputed, and the exact map against the averaged theory.

* Fig. 3 -- phi0 as a function of u, eq. (28) with gamma = sin(phi0/2), with the paper's
  readings and the bound u <= root of (31);
* Fig. 4 -- a as a function of u, eq. (29) derived and as printed
  (:func:`~vibrobot_env.paper.printed.amplitude_printed_29`), with the approximate system (35);
* Figs. 5-6 -- the motion from rest at phi0 = pi and pi/2: the exact ODE (6)-(8), its period
  means and steady window (:mod:`vibrobot_env.paper.exact_runs`), and the averaged transient;
* :func:`plot_exact_vs_averaged` -- the exact steady-state map against (28)-(29), versus phi0;
* ``fig_velocity_models.png`` -- V against phi0, both signs: the paper's model, the corrected
  model and the exact map (:mod:`vibrobot_env.paper.velocity_models`), with their errors.

matplotlib is imported by the functions that draw (the ``plot`` extra).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from vibrobot_env.averaged import amplitude_from_u, gamma_squared_from_u
from vibrobot_env.exact_map import SIGNS, VelocityMap, exact_velocity_map
from vibrobot_env.paper.comparison import averaged_steady_or_nan
from vibrobot_env.paper.printed import PAPER, amplitude_printed_29
from vibrobot_env.paper.reproduction import Reproduction
from vibrobot_env.paper.velocity_models import VelocityModels
from vibrobot_env.params import VibroParams

__all__ = ["FIGURES", "VELOCITY_MODELS_FIGURE", "plot_exact_vs_averaged", "write_figures"]

PI = math.pi


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _pi_ticks(ax: Any) -> None:
    ticks = [0, PI / 4, PI / 2, 3 * PI / 4, PI]
    ax.set_yticks(ticks)
    ax.set_yticklabels(["0", "π/4", "π/2", "3π/4", "π"])


def _fig3(rep: Reproduction, path: Path) -> None:
    plt = _plt()
    p = rep.params
    av, ah = rep.averaged["pi"], rep.averaged["half_pi"]
    u_max = av["u"]
    u = u_max * np.sin(np.linspace(0.0, 0.5 * PI, 800))
    g2 = np.minimum(gamma_squared_from_u(u, p), 1.0)
    phi0 = 2.0 * np.arcsin(np.sqrt(g2))
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(u, phi0, color="C0", lw=2, label="eq. (28), γ = sin(φ0/2) (this code)")
    ax.plot(
        [av["u"], ah["u"]],
        [PI, 0.5 * PI],
        "o",
        color="C0",
        ms=7,
        label=f"this code: u = {av['u']:.3f} (π), {ah['u']:.3f} (π/2)",
    )
    ax.plot([0.65, 0.5], [PI, 0.5 * PI], "x", color="C3", ms=9, mew=2, label="paper: u ≈ 0.65 (π), 0.5 (π/2)")
    ax.axvline(rep.approximate["u"], color="0.5", ls=":", lw=1)
    ax.annotate(
        f"root of (31)\nu = {rep.approximate['u']:.3f}\n(max u for φ0 ≤ π)",
        (rep.approximate["u"], 0.9),
        xytext=(0.40, 0.55),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "0.5"},
    )
    ax.annotate(
        f"threshold φ0 = {phi0[0]:.2f}\n(no motion below)",
        (0.0, phi0[0]),
        xytext=(0.05, 1.2),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "0.5"},
    )
    _pi_ticks(ax)
    ax.set_xlim(0.0, 0.7)
    ax.set_ylim(0.0, PI * 1.05)
    ax.set_xlabel("u = V / (√2 a)")
    ax.set_ylabel("phase shift φ0")
    ax.set_title("Fig. 3: phase shift φ0 as a function of u (prototype)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fig4(rep: Reproduction, path: Path) -> None:
    plt = _plt()
    p = rep.params
    av, ah = rep.averaged["pi"], rep.averaged["half_pi"]
    u = np.linspace(0.0, 0.75, 600)
    a = amplitude_from_u(u, p, p.delta)
    a_pr = amplitude_printed_29(u, p, p.delta)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.axvspan(av["u"], 0.75, color="0.9", label="u > u(φ0 = π): no steady state")
    ax.plot(u, a, color="C0", lw=2, label="eq. (29), derived form (used)")
    ax.plot(u, a_pr, color="C1", lw=1.5, ls="--", label="eq. (29) as printed (erratum)")
    ax.plot(
        [av["u"], ah["u"]],
        [av["a"], ah["a"]],
        "o",
        color="C0",
        ms=7,
        label=f"this code: a = {av['a']:.2f} (π), {ah['a']:.2f} (π/2)",
    )
    ax.plot(
        [0.65, 0.5],
        [3.1, 2.2],
        "x",
        color="C3",
        ms=9,
        mew=2,
        label="paper: a ≈ 3.1 (u ≈ 0.65), 2.2 (u = 0.5)",
    )
    ax.plot(
        [rep.approximate["u"]],
        [rep.approximate["a"]],
        "s",
        mfc="none",
        color="C2",
        ms=8,
        label=f"approximate system (35): a = {rep.approximate['a']:.2f}",
    )
    ax.set_xlim(0.0, 0.75)
    ax.set_ylim(0.0, 5.0)
    ax.set_xlabel("u = V / (√2 a)")
    ax.set_ylabel("amplitude a")
    ax.set_title("Fig. 4: amplitude a as a function of u (Δ = 1)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fig_sim(rep: Reproduction, key: str, label: str, paper_v: float, fig_no: int, path: Path) -> None:
    plt = _plt()
    run = rep.exact[key]
    tr = rep.transients[key]
    v_avg = rep.averaged[key]["velocity"]
    X_avg = np.concatenate([[0.0], np.cumsum(0.5 * (tr.velocity[1:] + tr.velocity[:-1]) * np.diff(tr.t))])
    fig, (ax1, ax2) = plt.subplots(
        2, 1, figsize=(7.2, 6.6), sharex=True, gridspec_kw={"height_ratios": [1, 1.2]}
    )
    for ax in (ax1, ax2):
        if run.steady:
            ax.axvspan(run.steady_start, run.steady_end, color="C2", alpha=0.10)
            ax.axvline(run.steady_start, color="C2", lw=1, ls="--")
        ax.axvline(run.settle_time, color="0.4", lw=0.8, ls=":")
    ax1.plot(run.t, run.X, color="C0", lw=1, label="exact ODE (6)-(8), X = (x1+x2)/2")
    ax1.plot(tr.t, X_avg, color="C1", lw=1.3, ls="--", label="averaged model, ∫V dt (from rest)")
    ax1.set_ylabel("X (units of l)")
    ax1.legend(loc="upper left", fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title(f"Fig. {fig_no}: motion from rest, φ0 = {label}, Δ = +1 (prototype)")
    tm = run.period_end - 0.5 * run.period
    ax2.plot(
        tm, run.period_mean, ".", color="C0", ms=2.5, label="exact ODE: mean velocity over each period 2π/ν"
    )
    ax2.plot(tr.t, tr.velocity, color="C1", lw=1.3, ls="--", label="averaged model: V(t) from rest")
    ax2.axhline(v_avg, color="C1", lw=1, label=f"averaged model: steady V = {v_avg:.3f}")
    ax2.axhline(paper_v, color="C3", lw=1, ls=":", label=f"paper, simulation: V ≈ {paper_v:g}")
    if run.steady:
        ax2.hlines(
            run.velocity,
            run.steady_start,
            run.steady_end,
            color="C2",
            lw=2.5,
            label=f"exact ODE: steady V = {run.velocity:.3f}",
        )
    ax2.set_xlabel("t (dimensionless, units of √((M+m)/c))")
    ax2.set_ylabel("velocity (l per time unit)")
    top = max(run.period_mean.max(), v_avg, paper_v)
    ax2.set_ylim(min(0.0, run.period_mean.min()) - 0.05, 1.15 * top)
    ax2.grid(alpha=0.3)
    ax2.legend(loc="lower right", fontsize=8)
    ax2.annotate(
        f"within 1 %\nfrom t = {run.settle_time:.0f}",
        (run.settle_time, 0.62 * run.velocity),
        xytext=(-6, 0),
        textcoords="offset points",
        ha="right",
        fontsize=8,
        color="0.3",
    )
    if run.steady:
        ax2.annotate(
            f"steady from t = {run.steady_start:.0f}:\n{run.window} consecutive period\n"
            f"means agree within {run.rtol:g}\n(relative), up to the end",
            (run.steady_start, 0.62 * run.velocity),
            xytext=(6, 0),
            textcoords="offset points",
            fontsize=8,
            color="C2",
        )
    else:
        ax2.text(0.5, 0.5, "NOT STEADY within the run", transform=ax2.transAxes, color="C3", ha="center")
    ax2.set_xlim(0.0, run.t[-1])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


FIGURES = ("fig3_phi0_of_u.png", "fig4_a_of_u.png", "fig5_sim_phi0_pi.png", "fig6_sim_phi0_half_pi.png")


def write_figures(rep: Reproduction, out: Path) -> list[Path]:
    """Write Figs. 3-6 and ``fig_velocity_models.png`` as PNG into ``out``; returns the paths
    (matplotlib imported here)."""
    paths = [out / name for name in (*FIGURES, VELOCITY_MODELS_FIGURE)]
    _fig3(rep, paths[0])
    _fig4(rep, paths[1])
    _fig_sim(rep, "pi", "π", PAPER["sim_pi.V"][1], 5, paths[2])
    _fig_sim(rep, "half_pi", "π/2", PAPER["sim_half_pi.V"][1], 6, paths[3])
    _fig_velocity_models(rep.velocity_models, paths[4])
    return paths


def plot_exact_vs_averaged(
    ax: Any = None,
    vmap: VelocityMap | None = None,
    *,
    quantity: str = "velocity",
    n_points: int = 400,
) -> Any:
    """Plot the exact map against the averaged theory, versus phi0, both detuning signs.

    ``quantity`` is ``"velocity"`` or ``"amplitude"``.  Grid nodes are marked; the averaged
    curve is drawn where :func:`vibrobot_env.averaged.steady_state` has a solution.  Needs
    matplotlib (imported here).  Returns the axes.
    """
    if quantity not in ("velocity", "amplitude"):
        raise ValueError(f"quantity must be 'velocity' or 'amplitude', got {quantity!r}")
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(7, 4.5))
    vmap = exact_velocity_map() if vmap is None else vmap
    phi = np.linspace(0.0, math.pi, n_points)
    colors = {1: "tab:blue", -1: "tab:red"}
    k = 0 if quantity == "velocity" else 1
    for s in SIGNS:
        r = vmap.row(s)
        fine = getattr(vmap, quantity)(phi, s)
        nodes = (vmap.velocity_grid if k == 0 else vmap.amplitude_grid)[r]
        ax.plot(phi, fine, color=colors[s], lw=1.8, label=f"exact ODE, Δ sign {s:+d}")
        ax.plot(vmap.phi0_grid, nodes, ".", color=colors[s], ms=2.5)
        avg = np.array([averaged_steady_or_nan(vmap.params, f, s)[k] for f in phi])
        ax.plot(phi, avg, "--", color=colors[s], lw=1.4, label=f"averaged (28)-(29), {s:+d}")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlim(0.0, math.pi)
    ax.set_xticks([0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi], ["0", "π/4", "π/2", "3π/4", "π"])
    ax.set_xlabel("phase shift φ0 [rad]")
    ax.set_ylabel("steady velocity V [l / time unit]" if k == 0 else "spring amplitude a [l]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax


#: File name of the three-model velocity figure (issue 23).
VELOCITY_MODELS_FIGURE = "fig_velocity_models.png"


def _fig_velocity_models(vm: VelocityModels, path: Path) -> None:
    """V against phi0, both signs: the paper's model, the corrected model and the exact map;
    below, each model's error in units of v_top."""
    plt = _plt()
    c = vm.curves
    phi = c["phi0"]
    colors = {1: "tab:blue", -1: "tab:red"}
    styles = {"paper": (":", 1.6), "corrected": ("--", 1.6), "exact": ("-", 2.4)}
    names = {"paper": "paper's model (28)-(29)", "corrected": "corrected model", "exact": "exact map"}
    fig, (ax1, ax2) = plt.subplots(
        2, 1, figsize=(7.2, 7.0), sharex=True, gridspec_kw={"height_ratios": [1.6, 1]}
    )
    for s in SIGNS:
        for m in ("exact", "paper", "corrected"):
            ls, lw = styles[m]
            alpha = 0.45 if m == "exact" else 1.0
            ax1.plot(
                phi, c[(m, s)], ls=ls, lw=lw, color=colors[s], alpha=alpha, label=f"{names[m]}, Δ sign {s:+d}"
            )
        nodes = vm.vmap.velocity_grid[vm.vmap.row(s)]
        ax1.plot(vm.vmap.phi0_grid, nodes, ".", color=colors[s], ms=2.0, alpha=0.6)
        for m in ("paper", "corrected"):
            ls, lw = styles[m]
            ax2.plot(phi, (c[(m, s)] - c[("exact", s)]) / vm.v_top, ls=ls, lw=lw, color=colors[s])
    overall = vm.worst_overall
    for ax in (ax1, ax2):
        ax.axvspan(0.0, vm.worst_from, color="0.92")
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.grid(alpha=0.3)
    ax1.set_ylabel("steady velocity V [l / time unit]")
    plant = "prototype" if vm.params == VibroParams.prototype() else "given params"
    ax1.set_title(f"Steady velocity V(φ0), {plant}: paper's model, corrected model, exact map", fontsize=10)
    ax1.legend(fontsize=7, ncol=2, loc="upper left")
    ax2.set_ylabel("(model − exact) / v_top")
    ax2.set_title(
        f"error in units of v_top = {vm.v_top:.3f}; worst for φ0 ≥ {vm.worst_from:g}: paper's model "
        f"{overall['paper']:.3f}, corrected {overall['corrected']:.4f}",
        fontsize=9,
    )
    ax2.text(
        0.5 * vm.worst_from,
        0.5,
        f"φ0 < {vm.worst_from:g}: excluded",
        transform=ax2.get_xaxis_transform(),
        ha="center",
        va="center",
        fontsize=7,
        rotation=90,
        color="0.4",
    )
    ax2.set_xlim(0.0, PI)
    ax2.set_xticks([0, PI / 4, PI / 2, 3 * PI / 4, PI], ["0", "π/4", "π/2", "3π/4", "π"])
    ax2.set_xlabel("phase shift φ0 [rad]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
