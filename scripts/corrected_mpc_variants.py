"""Variants of the corrected MPC on a benchmark suite, side by side (docs/mpc.md, "The corrected MPC").

Usage::

    PYTHONPATH=. python scripts/corrected_mpc_variants.py quick "base={}" \
        "no_cap=dict(max_amplitude=float('inf'))" "dwell=dict(settings=MPCSettings(min_sign_hold=3))"

The first argument is ``quick`` (the ``--quick`` suite, with the lighter plan search), a
suite name / YAML (``default``, ``full``; the full plan search), or ``tuning`` /
``tuning_default``: the full / default suite's groups with ``seed_base`` =
:data:`agents.evaluation.scenarios.TUNING_SEED` (episodes disjoint from the benchmark's;
settings are chosen there, docs/mpc.md).  Each further argument is ``name=dict(...)``: keyword
arguments of :class:`agents.controllers.corrected_mpc.CorrectedMPCController`
(``MPCSettings`` and ``inf`` are available); ``name=feedback`` adds the feedback controller's
row.  One replicate; per-group mean |v - r| / v_top, the largest |x2 - x1| and the collisions
of each variant, then its per-episode errors.  ``CORRECTED_MPC_GROUPS=a,b`` keeps only those
groups.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from math import inf

from agents.benchmarking.benchmark import run_benchmark, usable_cpus
from agents.benchmarking.suite import full_suite, load_suite
from agents.controllers.corrected_mpc import CORRECTED_MPC_SETTINGS, CorrectedMPCController
from agents.controllers.feedback import FeedbackController
from agents.controllers.mpc_common import MPCSettings, quick_settings
from agents.evaluation.scenarios import TUNING_SEED
from vibrobot_env.envs import VibroBotEngine


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__)
        return 2
    core = VibroBotEngine(1, None)
    quick = argv[0] == "quick"
    if quick:
        suite = full_suite(quick=True)
    elif argv[0] in ("tuning", "tuning_default"):
        suite = replace(load_suite("full" if argv[0] == "tuning" else "default"), seed_base=TUNING_SEED)
    else:
        suite = load_suite(argv[0])
    keep = [g for g in os.environ.get("CORRECTED_MPC_GROUPS", "").split(",") if g]
    if keep:
        suite = replace(suite, groups=[g for g in suite.groups if g.name in keep])
    policies = {}
    for spec in argv[1:]:
        name, text = spec.split("=", 1)
        if text == "feedback":
            policies[name] = FeedbackController.from_env(core)
            continue
        kwargs = eval(text, {"MPCSettings": MPCSettings, "inf": inf, "float": float})
        settings = kwargs.pop("settings", CORRECTED_MPC_SETTINGS)
        policies[name] = CorrectedMPCController(
            core.params,
            v_top=core.scales.velocity,
            settings=quick_settings(settings) if quick else settings,
            **kwargs,
        )
    started = time.perf_counter()
    data, _ = run_benchmark(policies, suite, workers=usable_cpus())
    results = data["results"]
    groups = list(next(iter(results.values())))
    print("variant".ljust(14), " ".join(g[:11].rjust(11) for g in groups), " max|x2-x1| collisions")
    for name, res in results.items():
        row = " ".join(f"{res[g]['mean_abs_error']:11.4f}" for g in groups)
        defl = max(res[g]["max_deflection"] for g in groups)
        coll = sum(res[g]["collisions"] for g in groups if g != "overall")
        print(name.ljust(14), row, f"{defl:10.1f} {coll:10.0f}")
    for name, res in results.items():
        hit = {
            g: (res[g]["collisions"], round(res[g]["max_deflection"], 1)) for g in groups if g != "overall"
        }
        print(name, "collisions, max|x2-x1| per group:", hit)
    for name in results:
        per = data["episodes"][name]
        print(name, {g: [round(x, 3) for x in per[g]["mean_abs_error"]] for g in groups if g in per})
    print(f"{time.perf_counter() - started:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
