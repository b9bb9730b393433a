"""Test-only: ``vibrobot`` with faults injected into the trials of its sweeps.

Run as ``python tests/sweep_faults.py sweep ...`` (the arguments of ``vibrobot``), with the
faults as JSON in the environment variable ``VIBROBOT_TEST_FAULTS``: a list of ``{kind, seed,
phase, times, marker_dir, wait_s}``:

* ``kind: crash`` raises :class:`~agents.distributed.sweep_trial.TrialFailure`;
* ``kind: hang`` sleeps ``wait_s`` seconds (default 300), e.g. while a test interrupts the
  driver, then raises;
* ``wipe: true`` first removes the trial's local ``training`` folder (a retry on another node).

Each fault fires at most ``times`` times (counted with marker files in ``marker_dir``, an
absolute path on a filesystem the trials share) in the trials of seed ``seed``, when the trial
reaches ``phase``: ``start`` (before training) or ``trained`` (before the benchmark).

The sweep's trainable is replaced by :func:`trial_with_faults`, which runs the real
:func:`~agents.distributed.sweep_trial.run_trial` with an ``on_phase`` hook.  Defined in
``__main__``, it is shipped to the Ray workers by value (cloudpickle), faults included.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

FAULTS: list[dict[str, Any]] = json.loads(os.environ.get("VIBROBOT_TEST_FAULTS", "[]"))


def inject_faults(faults: list[dict[str, Any]], phase: str, config: dict[str, Any]) -> None:
    """Fire the faults of ``faults`` that match ``config["seed"]`` and ``phase``."""
    from agents.distributed.sweep_trial import TrialFailure

    for i, fault in enumerate(faults):
        if fault.get("seed") != config.get("seed") or fault.get("phase", "start") != phase:
            continue
        marker_dir = Path(fault["marker_dir"])
        marker_dir.mkdir(parents=True, exist_ok=True)
        tag = f"fault{i}_{fault['kind']}_seed{config['seed']}_{phase}"
        fired = len(list(marker_dir.glob(tag + "_*")))
        if fired >= int(fault.get("times", 1)):
            continue
        (marker_dir / f"{tag}_{fired}").write_text(str(time.time()))
        if fault.get("wipe"):
            # as when the retry lands on another node: the trial's local training folder is gone
            import shutil

            from ray import tune

            shutil.rmtree(Path(tune.get_context().get_trial_dir()) / "training", ignore_errors=True)
        if fault["kind"] == "crash":
            raise TrialFailure(f"injected crash #{fired + 1} (seed {config['seed']}, {phase})")
        if fault["kind"] == "hang":
            time.sleep(float(fault.get("wait_s", 300)))
            raise TrialFailure("injected hang: nobody stopped the trial")
        raise ValueError(f"unknown fault kind {fault['kind']!r}")


def trial_with_faults(
    config: dict[str, Any], spec: dict[str, Any], baselines: dict[str, float] | None = None
) -> None:
    """The real trial, with :data:`FAULTS` injected at its phases."""
    from agents.distributed.sweep_trial import run_trial

    faults = FAULTS
    run_trial(config, spec, baselines, on_phase=lambda phase, cfg: inject_faults(faults, phase, cfg))


def main(argv: list[str]) -> int:
    import agents.distributed.sweep as sweep
    from vibrobot_cli.main import main as vibrobot

    sweep.run_trial = trial_with_faults  # the trainable that run_sweep/resume_sweep build
    return vibrobot(argv)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo, as with -m
    raise SystemExit(main(sys.argv[1:]))
