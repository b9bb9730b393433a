"""Why learned policies keep a steady-state error: bias, measurement ripple and chatter.

    python scripts/steady_precision.py [NAME=MODEL.zip ...]

Runs the exact-map and feedback controllers and the given models on the suite's constant
targets (``configs/benchmark/default.yaml``: ``constant``, nominal plant, and ``constant_dr``,
randomised plant with observation noise) and prints, over the last 30 of each episode's 100
steps, per policy and group (medians over episodes, units of v_top and rad):

* ``|e|``: the mean tracking error ``|v - r| / v_top``;
* ``bias``: ``|mean(v) - r| / v_top``, the part of it a constant command leaves;
* ``ripple``: the standard deviation of the measured interval velocity ``v / v_top``;
* ``phase std``: the standard deviation of the phase command (0 for a policy that holds).

A constant command on the nominal plant gives a ripple of 0 (the 5-period interval mean of a
periodic steady motion is constant): a ripple is made by the policy's own chatter.
"""

from __future__ import annotations

import sys

import numpy as np

from agents.benchmarking.benchmark import velocity_range
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.suite import default_suite
from agents.evaluation.rollout import rollout
from agents.rl.policy import SB3Policy

WINDOW = 30


def main(argv: list[str]) -> None:
    suite = default_suite()
    v_top, v_range = velocity_range(suite)
    policies = standard_policies(None, ["exact_map", "feedback"])
    for item in argv:
        name, _, path = item.partition("=")
        policies[name] = SB3Policy.load(path)
    print("| policy | group | \\|e\\| | bias | ripple | phase std [rad] |")
    print("|---|---|---|---|---|---|")
    for group in (g for g in suite.groups if g.name in ("constant", "constant_dr")):
        episodes = group.episodes(v_range)
        for name, policy in policies.items():
            ro = rollout(policy, episodes, group.config, steps=group.steps)
            v = ro.velocity[:, -WINDOW:] / v_top
            r = ro.target[:, -WINDOW:] / v_top
            cells = (
                np.median(np.mean(np.abs(v - r), axis=1)),
                np.median(np.abs(v.mean(axis=1) - r.mean(axis=1))),
                np.median(np.std(v, axis=1)),
                np.median(np.std(ro.phase_command[:, -WINDOW:], axis=1)),
            )
            print(f"| {name} | {group.name} | " + " | ".join(f"{c:.4f}" for c in cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
