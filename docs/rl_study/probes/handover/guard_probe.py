"""The amplitude guard on the collision of seed 3's student (issue 22, session 10).

    python docs/rl_study/probes/handover/guard_probe.py

Seed 3's history student (the committed ``agents/pretrained/dagger.zip``), switched at 20
intervals with the bumpless handover, on the default suite's ``steps_dr`` group, with the
amplitude guard (:class:`agents.rl.switched.SwitchedPolicy`'s ``amplitude_guard``) off and at
three values: collisions, mean error and the largest deflection.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.benchmarking.benchmark import velocity_range
from agents.benchmarking.suite import default_suite
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import rollout
from agents.rl.policy import SB3Policy
from agents.rl.switched import SwitchedPolicy

ROOT = Path(__file__).resolve().parents[4]

suite = default_suite()
_, v_range = velocity_range(suite)
group = next(g for g in suite.groups if g.name == "steps_dr")
episodes = group.episodes(v_range, suite.seed_base)
student = SB3Policy.load(ROOT / "docs" / "rl_study" / "dagger" / "history_seed3" / "best_model.zip")
for guard in (np.inf, 3.5, 3.0, 2.5):
    policy = SwitchedPolicy(student, 20, bumpless=True, amplitude_guard=guard)
    ro = rollout(policy, episodes, group.config, steps=group.steps)
    m = tracking_metrics(ro)
    print(
        f"guard {guard}: collisions {int((ro.terminal_event != 0).sum())}, "
        f"error {m['mean_abs_error'].mean():.4f}, largest deflection {np.abs(ro.deflection).max():.2f} l"
    )
