"""How often do the learned policies reach the envelope on many validation episodes?

The study's selection rules require a model's *validation* episodes (16-32 of them, seeds
``EVAL_SEED + i``) to keep clear of the envelope, and the suite then counts collisions on its
144-360 episodes.  Neither number can show a rate below about 1 %.  This probe runs each
policy on ``--episodes`` validation episodes of its own training env (the seeds
``EVAL_SEED + i``, disjoint from the suite's and the tuning's) and counts the episodes that
end at the envelope (a collision of the bodies or an over-stretched spring).  It also runs some
of them behind the amplitude guard of the switched rows (``SwitchedPolicy`` with a transient
that lasts the whole episode: the learned policy acts until the measured spring amplitude
passes the guard, then the feedback controller until a target jump below it).

    PYTHONPATH=. python docs/rl_study/probes/envelope/envelope_probe.py --episodes 512

writes ``results.json`` beside this file (docs/rl_study.md, "How often the learned policies
reach the envelope").  ``--models A B ...`` runs only those (no guard) into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from agents.controllers.feedback import FeedbackController
from agents.evaluation.rollout import with_policy_overrides
from agents.evaluation.scenarios import EVAL_SEED
from agents.rl import SB3Policy, load_trained_policy
from agents.rl.dagger import step_live
from agents.rl.ensemble import EnsemblePolicy
from agents.rl.switched import SELECTED_AMPLITUDE_GUARD, SwitchedPolicy
from vibrobot_env.envs import VibroBotEngine

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[3]
STUDENT = "docs/rl_study/dagger/history_seed{}/best_model.zip"
#: The packaged models, the study's runs and students, the ensembles of four of the study.
MODELS = (
    [
        f"agents/pretrained/{n}.zip"
        for n in ("ppo", "ppo_memory", "sac", "ppo_residual", "ppo_large", "ppo_memory_large", "dagger")
    ]
    + ["agents/pretrained/dagger_ensemble"]
    + sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs/rl_study/runs").glob("*/model.zip"))
    + [STUDENT.format(s) for s in range(20)]
    + ["+".join(STUDENT.format(s) for s in range(k, k + 4)) for k in range(0, 20, 4)]
    + sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs/rl_study/distil").glob("seed*/best_model.zip"))
)
#: Behind the amplitude guard: the packaged single models that collide on the full suite.
GUARDED = (
    "agents/pretrained/dagger.zip",
    "agents/pretrained/sac.zip",
    "agents/pretrained/ppo_memory_large.zip",
)
GUARDS = (SELECTED_AMPLITUDE_GUARD, 2.5, 2.0)


def load(spec: str):
    if "+" in spec:
        return EnsemblePolicy([SB3Policy.load(ROOT / p) for p in spec.split("+")])
    return load_trained_policy(ROOT / spec)


def training_config(policy) -> dict:
    member = policy.members[0] if isinstance(policy, EnsemblePolicy) else policy
    return with_policy_overrides(dict(member.meta.get("env_config") or {}), policy)


def run(policy, config: dict, n: int) -> dict:
    """Mean |v - r| / v_top (an ended episode's over the steps it ran) and the episodes that
    ended at the envelope, on the validation episodes ``EVAL_SEED + i``, ``i < n``."""
    engine = VibroBotEngine(n, config)
    for i in range(n):
        engine.reset_one(i, seed=EVAL_SEED + i)
    v_top = float(engine.scales.velocity)
    sums, counts = np.zeros(n), np.zeros(n)
    ended = np.zeros(n, dtype=bool)
    obs, state, starts = engine.obs.copy(), None, np.ones(n, dtype=bool)
    for _ in range(int(engine.max_steps)):
        live = ~ended
        actions, state = policy.predict(obs, state, starts, deterministic=True)
        starts = np.zeros(n, dtype=bool)
        obs, error = step_live(engine, np.asarray(actions, dtype=np.float64), ended)
        sums[live] += error[live]
        counts[live] += 1
        if ended.all():
            break
    return {"error": float(np.mean(sums / counts / v_top)), "ended": int(ended.sum()), "episodes": n}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=512)
    parser.add_argument("--models", nargs="+", help="only these (paths from the root; + joins an ensemble)")
    parser.add_argument("--out", default=str(HERE / "results.json"))
    args = parser.parse_args()
    n = args.episodes
    if args.models:  # these policies only, no guard
        found = {
            spec: run(policy, training_config(policy), n)
            for spec, policy in ((m, load(m)) for m in args.models)
        }
        for spec, result in found.items():
            print(f"{spec}: {result}", flush=True)
        Path(args.out).write_text(
            json.dumps({"episodes": n, "eval_seed": EVAL_SEED, "policies": found}, indent=1) + "\n"
        )
        return
    results: dict = {"episodes": n, "eval_seed": EVAL_SEED, "policies": {}, "guarded": {}}
    first = load(GUARDED[0])
    plain = {k: v for k, v in training_config(first).items() if k != "observation"}
    results["feedback"] = run(FeedbackController(), plain, n)  # the DAgger students' env
    print(f"feedback controller (the students' env): {results['feedback']}", flush=True)
    for spec in MODELS:
        t = time.perf_counter()
        policy = load(spec)
        results["policies"][spec] = run(policy, training_config(policy), n)
        print(f"{spec}: {results['policies'][spec]} ({time.perf_counter() - t:.0f} s)", flush=True)
    for spec in GUARDED:
        policy = load(spec)
        for guard in GUARDS:
            guarded = SwitchedPolicy(policy, 10**6, bumpless=True, amplitude_guard=guard)
            results["guarded"][f"{spec} @ {guard:.4f}"] = run(guarded, training_config(policy), n)
            print(f"{spec} guard {guard:.3f}: {results['guarded'][f'{spec} @ {guard:.4f}']}", flush=True)
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
