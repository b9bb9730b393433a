"""Tuning of :class:`~agents.controllers.FeedbackController` by batched search on training scenarios.

Design notes and rationale: docs/agents_design.md, section ``agents/controllers/tuning.py``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from agents.controllers.base import default_v_top
from agents.controllers.feedback import FeedbackController, FeedbackGains
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import Episode, rollout
from agents.evaluation.scenarios import TUNING_SEED, constant_episodes, step_episodes
from vibrobot_env.config import load_config
from vibrobot_env.envs import plant_scales
from vibrobot_env.files import json_safe
from vibrobot_env.params import VibroParams

__all__ = ["DEFAULT_SEARCH", "TUNING_START", "coordinate_search", "evaluate_candidates", "training_scenarios"]

#: The initial point of :func:`coordinate_search`: the hand-set gains before tuning (the
#: ``start`` of agents/feedback_tuning.json).
TUNING_START = FeedbackGains(
    ki=0.5,
    kp=0.0,
    kd=0.0,
    settle_band=0.02,
    int_band=0.3,
    i_max=0.4,
    keep=1.0,
    brake_on=0.3,
    brake_off=0.1,
    lead=1.0,
    brake_phase=math.pi,
    brake_sign=-1.0,
    rev_phase=math.pi,
    rev_sign=-1.0,
    boost_on=math.inf,
    boost_off=0.1,
    boost_phase=math.pi,
)

#: Values tried per gain by :func:`coordinate_search` (units of v_top where applicable).
DEFAULT_SEARCH: dict[str, list[float]] = {
    "ki": [0.2, 0.35, 0.5, 0.7, 1.0],
    "settle_band": [0.01, 0.02, 0.04, 0.08],
    "int_band": [0.1, 0.2, 0.3, 0.5],
    "i_max": [0.2, 0.4, 0.6],
    "kp": [0.0, 0.1, 0.25, 0.5, 1.0],
    "kd": [0.0, 0.25, 0.5, 1.0, 2.0],
    "brake_on": [0.2, 0.3, 0.5, 0.8, math.inf],
    "brake_off": [0.0, 0.1, 0.2, 0.4],
    "lead": [0.0, 1.0, 2.0, 3.0],
    "brake_phase": [0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi],
    "brake_sign": [-1.0, 1.0],
    "rev_phase": [0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi],
    "rev_sign": [-1.0, 1.0],
    "keep": [0.0, 0.5, 1.0],
    "boost_on": [0.2, 0.4, 0.6, math.inf],
    "boost_off": [0.0, 0.1, 0.2, 0.4],
    "boost_phase": [math.pi / 2, 3 * math.pi / 4, math.pi],
}


def training_scenarios(
    n_constant: int = 12,
    n_steps: int = 24,
    seed: int = TUNING_SEED,
    v_range: tuple[float, float] | None = None,
) -> list[tuple[str, dict[str, Any] | None, list[Episode], int]]:
    """``(group, env config, episodes, steps)`` for the four tuning groups."""
    if v_range is None:
        sc = plant_scales(VibroParams.prototype())
        v_range = (0.9 * sc.v_min, 0.9 * sc.v_max)
    lo, hi = v_range
    const = np.linspace(lo, hi, n_constant)
    dr = load_config("domain_randomized")
    return [
        ("constant", None, constant_episodes(const, seed), 100),
        ("steps", None, step_episodes(n_steps, seed + 1000, v_range, 200), 200),
        ("constant_dr", dr, constant_episodes(const, seed + 2000), 100),
        ("steps_dr", dr, step_episodes(n_steps, seed + 3000, v_range, 200), 200),
    ]


def evaluate_candidates(
    candidates: list[FeedbackGains],
    scenarios=None,
    params: VibroParams | None = None,
    feedforward: str = "exact",
) -> np.ndarray:
    """Mean absolute tracking error of every candidate on every scenario group, shape
    (n_candidates, n_groups), all candidates simulated in one batch per group."""
    params = VibroParams.prototype() if params is None else params
    scenarios = training_scenarios() if scenarios is None else scenarios
    v_top = default_v_top(params)
    n_c = len(candidates)
    names = [f.name for f in FeedbackGains.__dataclass_fields__.values()]
    out = np.zeros((n_c, len(scenarios)))
    for g, (_, cfg, episodes, steps) in enumerate(scenarios):
        n_e = len(episodes)
        stacked = {k: np.repeat([float(getattr(c, k)) for c in candidates], n_e) for k in names}
        ctl = FeedbackController(params, v_top, gains=FeedbackGains(**stacked), feedforward=feedforward)
        ro = rollout(ctl, episodes * n_c, cfg, steps=steps)
        mae = tracking_metrics(ro)["mean_abs_error"].reshape(n_c, n_e)
        out[:, g] = mae.mean(axis=1)
    return out


def coordinate_search(
    start: FeedbackGains | None = None,
    search: dict[str, list[float]] | None = None,
    passes: int = 2,
    scenarios=None,
    feedforward: str = "exact",
    verbose: bool = True,
) -> tuple[FeedbackGains, list[dict[str, Any]]]:
    """Sweep each gain of ``search`` in turn (others fixed), keep the best, ``passes`` times,
    starting from ``start`` (default :data:`TUNING_START`).

    Returns the best gains and a log of every sweep (gain, values, scores).
    """
    best = TUNING_START if start is None else start
    search = DEFAULT_SEARCH if search is None else search
    scenarios = training_scenarios() if scenarios is None else scenarios
    log = []
    best_score = float(evaluate_candidates([best], scenarios, feedforward=feedforward).mean())
    if verbose:
        print(f"start: {best_score:.4f}")
    for p, (name, values) in itertools.product(range(passes), search.items()):
        cands = [replace(best, **{name: v}) for v in values]
        t0 = time.perf_counter()
        scores = evaluate_candidates(cands, scenarios, feedforward=feedforward)
        total = scores.mean(axis=1)
        j = int(np.argmin(total))
        if total[j] < best_score - 1e-6:
            best, best_score = cands[j], float(total[j])
        log.append(
            {
                "pass": p,
                "gain": name,
                "values": list(values),
                "scores": total.tolist(),
                "groups": scores.tolist(),
                "chosen": float(getattr(best, name)),
                "best": best_score,
            }
        )
        if verbose:
            print(
                f"pass {p} {name:12s} "
                + " ".join(f"{v:g}:{s:.4f}" for v, s in zip(values, total, strict=True))
                + f" -> {getattr(best, name):g} ({best_score:.4f}, {time.perf_counter() - t0:.0f}s)"
            )
    return best, log


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=2)
    parser.add_argument("--feedforward", default="exact", choices=("exact", "averaged"))
    parser.add_argument("--out", default=None, help="write the search log as JSON here")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    best, log = coordinate_search(passes=args.passes, feedforward=args.feedforward)
    print("best gains:", best.to_dict(), f"({time.perf_counter() - t0:.0f} s)")
    if args.out:
        import sys

        args_used = sys.argv[1:] if argv is None else argv
        record = {
            "command": " ".join(["python -m agents.controllers.tuning", *args_used]),
            "objective": "mean over the 4 training groups of the mean |v - r| / v_top",
            "seed": TUNING_SEED,
            "wall_time_s": round(time.perf_counter() - t0, 1),
            "start": TUNING_START.to_dict(),
            "best": best.to_dict(),
            "log": log,
        }
        with open(args.out, "w") as fh:
            json.dump(json_safe(record), fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
