"""Two more settings of the switched composition, measured on the tuning scenarios (issue 22,
session 10).  A probe, not a library option: the subclasses below are its own.

    python docs/rl_study/probes/handover/handover_probe.py --out docs/rl_study/probes/handover/results.json \\
        docs/rl_study/dagger/history_age_seed0 docs/rl_study/dagger/history_age_seed1

* ``adaptive``: hand over as soon as the tracking error has stayed within ``band`` for ``m``
  intervals (after at least ``k_min`` of the student's), at the latest after ``k_max``;
* ``hold``: the student's phase command is held while its new one is within ``tol`` rad of it
  (same detuning sign): a deadband against chatter.

Each against the selected composition (20 intervals, bumpless, the amplitude guard), mean
error over the tuning scenarios' four groups and the control changes per episode.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.controllers.tuning import training_scenarios
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import rollout
from agents.rl.policy import SB3Policy
from agents.rl.switched import SwitchedPolicy
from vibrobot_env.envs.data_contract import OBS_TRACKING_ERROR

ROOT = Path(__file__).resolve().parents[4]


def _selection() -> dict:
    return json.loads((ROOT / "docs" / "rl_study" / "switched_age" / "selection.json").read_text())


class Adaptive(SwitchedPolicy):
    """Hand over once ``|e| <= band`` for ``m`` intervals, after at least ``k_min``."""

    def __init__(self, student, k_min, k_max, band, m, **kwargs):
        super().__init__(student, k_max, **kwargs)
        self.k_min, self.band, self.m, self.count = k_min, band, m, None

    def _act(self, obs, state, deterministic):
        if self.count is None or self.count.size != obs.shape[0] or not np.isfinite(state[:, -2]).any():
            self.count = np.zeros(obs.shape[0])
        ok = np.abs(obs[:, OBS_TRACKING_ERROR]) <= self.band
        self.count = np.where(ok, self.count + 1, 0)
        since = state[:, -2] + 1
        early = (since >= self.k_min) & (self.count >= self.m) & (since < self.transient_steps)
        if early.any():
            state = state.copy()
            state[early, -2] = self.transient_steps - 1  # the handover happens on this step
        return super()._act(obs, state, deterministic)


class Hold(SwitchedPolicy):
    """The student's phase command held while the new one is within ``tol`` rad of it."""

    def __init__(self, student, k, tol, **kwargs):
        super().__init__(student, k, **kwargs)
        self.tol = tol

    def _act(self, obs, state, deterministic):
        previous = state[:, -4:-2].copy()
        actions, new_state = super()._act(obs, state, deterministic)
        learned = new_state[:, -2] < self.transient_steps
        same_sign = np.sign(previous[:, 1]) == np.sign(actions[:, 1])
        small = np.abs(actions[:, 0] - previous[:, 0]) * np.pi / 2 <= self.tol
        going_on = np.isfinite(state[:, -2]) & (state[:, -2] + 1 == new_state[:, -2])
        keep = learned & same_sign & small & going_on
        actions = actions.copy()
        actions[keep, 0] = previous[keep, 0]
        new_state[learned, -4:-2] = actions[learned]
        return actions, new_state


def tuning(policy) -> tuple[float, float]:
    errors, changes = [], []
    for _, config, episodes, steps in training_scenarios():
        m = tracking_metrics(rollout(policy, episodes, config, steps=steps))
        errors.append(float(np.mean(m["mean_abs_error"])))
        changes.append(float(np.mean(m["control_changes"])))
    return float(np.mean(errors)), float(np.mean(changes))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    sel = _selection()
    k, kw = sel["transient_steps"], {"bumpless": sel["bumpless"], "amplitude_guard": sel["amplitude_guard"]}
    rows = {}
    for run in args.runs:
        st = SB3Policy.load(Path(run) / "best_model.zip")
        variants = {
            "selected": SwitchedPolicy(st, k, **kw),
            "adaptive k_min 8, k_max 30, band 0.02, m 3": Adaptive(st, 8, 30, 0.02, 3, **kw),
            "adaptive k_min 12, k_max 30, band 0.03, m 2": Adaptive(st, 12, 30, 0.03, 2, **kw),
            "hold 0.1 rad": Hold(st, k, 0.1, **kw),
            "hold 0.2 rad": Hold(st, k, 0.2, **kw),
        }
        rows[run] = {name: tuning(policy) for name, policy in variants.items()}
        for name, (error, changes) in rows[run].items():
            print(f"{run} | {name} | {error:.4f} | {changes:.1f}", flush=True)
    Path(args.out).write_text(json.dumps({"selection": sel, "runs": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
