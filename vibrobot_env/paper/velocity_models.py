"""Three velocity models side by side: the paper's averaged model, the corrected one, the exact map.

:func:`compare_velocity_models` puts, for both detuning signs, the steady velocity V of

* **the paper's model** -- the steady state of (28)-(29), :func:`vibrobot_env.averaged.steady_state`
  (the reference of the section-4 table; ``None`` below its threshold, where it has no motion);
* **the corrected model** -- :func:`vibrobot_env.averaged_corrected.corrected_steady_state`
  (issue 23; ``docs/averaged_model.md``, "A corrected averaged model"), which runs nothing of the
  exact plant;
* **the exact map** -- the exact ODE's measured steady velocity,
  :meth:`vibrobot_env.exact_map.VelocityMap.velocity` of :func:`~vibrobot_env.exact_map.exact_velocity_map`
  (PCHIP between its nodes, exact at them),

next to each other at the phase shifts :data:`TABLE_PHI0S`, with the errors
``(model - exact) / v_top``.  ``v_top = max(|v_min|, |v_max|)`` of the exact map is the top speed
the environment normalises by (``vibrobot_env.envs.plant_scales(p).velocity``: 3.122 at the
prototype).  The *worst* error of each model is ``max |model - exact| / v_top`` over the exact
map's own nodes with ``phi0`` in [:data:`WORST_FROM`, pi] (node values: no interpolation), the
model solved at each node.  At small phi0 (up to about 0.25 at the prototype) the bodies stick
and slip, which neither averaged model describes; [0.3, pi] is the range of issue 23's targets
(``docs/averaged_model.md``).

``vibrobot reproduce`` writes the result as ``velocity_models.md`` (:mod:`~vibrobot_env.paper.report`),
in ``numbers.json`` (:meth:`VelocityModels.summary`) and as ``fig_velocity_models.png``
(:mod:`~vibrobot_env.paper.figures`).  For parameters other than the prototype's the exact map is
computed (minutes) or read from its disk cache.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vibrobot_env.averaged_corrected import corrected_steady_state, corrected_steady_velocity
from vibrobot_env.exact_map import SIGNS, VelocityMap, exact_velocity_map
from vibrobot_env.paper.comparison import averaged_steady_or_nan
from vibrobot_env.params import VibroParams

__all__ = ["MODELS", "TABLE_PHI0S", "WORST_FROM", "VelocityModels", "compare_velocity_models"]

PI = math.pi

#: Phase shifts of the table (rad): below the paper's threshold, near the plant's zero of sign -1,
#: through the middle, and pi.
TABLE_PHI0S = (0.2, 0.57, 1.0, 1.67, 2.2, 2.7, PI)

#: The worst error is taken over phi0 in [WORST_FROM, pi] (the stick-free part of the plant).
WORST_FROM = 0.3

#: The two averaged models, in table order.
MODELS = ("paper", "corrected")

#: Points of the curves drawn in ``fig_velocity_models.png``.
CURVE_POINTS = 400


def _or_none(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def _paper_velocity(params: VibroParams, phi0: float, sign: int) -> float:
    """The paper's steady V, NaN where (28) has no solution."""
    return averaged_steady_or_nan(params, phi0, sign)[0]


def _corrected_velocity(params: VibroParams, phi0: float, sign: int) -> float:
    """The corrected steady V (Newton), NaN where the model has no regular steady state."""
    try:
        return corrected_steady_state(params, phi0, sign).velocity
    except ValueError:
        return math.nan


_SOLVERS = {"paper": _paper_velocity, "corrected": _corrected_velocity}


@dataclass(frozen=True)
class VelocityModels:
    """The comparison of :func:`compare_velocity_models`.

    ``rows``: one dict per (phi0, sign) of the table: ``phi0, sign, paper, corrected, exact``
    (velocities; ``None`` where a model has no steady state) and ``paper_error,
    corrected_error`` (``(model - exact) / v_top``, signed).  ``worst``: one dict per (model,
    sign): ``model, sign, error`` (``max |model - exact| / v_top`` over the map's nodes in
    [``worst_from``, pi]), ``phi0`` (where), ``nodes`` (how many), ``missing`` (nodes where the
    model has no steady state, left out).  ``curves``: the figure's V against phi0 (``phi0`` and
    ``(model, sign) -> array``; the corrected curve is its interpolated table,
    :func:`~vibrobot_env.averaged_corrected.corrected_steady_velocity`).
    """

    params: VibroParams
    v_top: float
    worst_from: float
    rows: list[dict[str, Any]]
    worst: list[dict[str, Any]]
    vmap: VelocityMap = field(repr=False)
    curves: dict[str, Any] = field(repr=False)

    @property
    def worst_overall(self) -> dict[str, float | None]:
        """Each model's worst error over both signs, in units of v_top."""
        return {
            m: max(
                (w["error"] for w in self.worst if w["model"] == m and w["error"] is not None), default=None
            )
            for m in MODELS
        }

    def summary(self) -> dict[str, Any]:
        """The JSON document of the comparison (key ``velocity_models`` of ``numbers.json``)."""
        return {
            "description": "Steady velocity V of the paper's averaged model (28)-(29), the corrected "
            "averaged model (vibrobot_env.averaged_corrected) and the exact map, both detuning signs. "
            "Errors are (model - exact) / v_top, v_top = the exact map's top speed; worst = max over "
            "the exact map's nodes with phi0 in [worst_from, pi]. See velocity_models.md.",
            "v_top": self.v_top,
            "worst_from": self.worst_from,
            "rows": self.rows,
            "worst": self.worst,
            "worst_overall": self.worst_overall,
        }


def compare_velocity_models(
    params: VibroParams | None = None,
    phi0s: tuple[float, ...] = TABLE_PHI0S,
    worst_from: float = WORST_FROM,
    vmap: VelocityMap | None = None,
) -> VelocityModels:
    """The paper's model, the corrected model and the exact map at ``phi0s``, both signs, and
    the worst error of each model over the map's nodes in [``worst_from``, pi] (see the module
    docstring)."""
    p = VibroParams.prototype() if params is None else params
    vmap = exact_velocity_map(p) if vmap is None else vmap
    v_top = max(abs(vmap.v_min), abs(vmap.v_max))
    rows = []
    for s in SIGNS:
        for f in phi0s:
            exact = float(vmap.velocity(f, s))
            row: dict[str, Any] = {"phi0": float(f), "sign": s}
            for m in MODELS:
                row[m] = _or_none(_SOLVERS[m](p, float(f), s))
            row["exact"] = exact
            for m in MODELS:
                row[f"{m}_error"] = None if row[m] is None else (row[m] - exact) / v_top
            rows.append(row)
    in_range = vmap.phi0_grid >= worst_from
    nodes = vmap.phi0_grid[in_range]
    worst = []
    for m in MODELS:
        for s in SIGNS:
            exact_nodes = vmap.velocity_grid[vmap.row(s)][in_range]
            v = np.array([_SOLVERS[m](p, float(f), s) for f in nodes])
            err = np.abs(v - exact_nodes) / v_top
            ok = np.isfinite(err)
            k = int(np.argmax(np.where(ok, err, -1.0)))
            worst.append(
                {
                    "model": m,
                    "sign": s,
                    "error": float(err[k]) if ok.any() else None,
                    "phi0": float(nodes[k]) if ok.any() else None,
                    "nodes": int(nodes.size),
                    "missing": int((~ok).sum()),
                }
            )
    return VelocityModels(p, v_top, float(worst_from), rows, worst, vmap, _curves(p, vmap))


def _curves(params: VibroParams, vmap: VelocityMap) -> dict[str, Any]:
    """V against phi0 on :data:`CURVE_POINTS` points of [0, pi] for the figure."""
    phi = np.linspace(0.0, PI, CURVE_POINTS)
    curves: dict[str, Any] = {"phi0": phi}
    for s in SIGNS:
        paper: NDArray[np.float64] = np.array([_paper_velocity(params, float(f), s) for f in phi])
        curves[("paper", s)] = paper
        curves[("corrected", s)] = np.asarray(corrected_steady_velocity(params, phi, s), dtype=np.float64)
        curves[("exact", s)] = np.asarray(vmap.velocity(phi, s), dtype=np.float64)
    return curves
