"""The 128-episode DAgger students (iteration 3) and the committed seeds 0 and 1, switched (20,
bumpless, guard), on the default suite, one replicate:

    python docs/rl_study/probes/dagger_episodes128/suite_check.py
"""

from agents.benchmarking.benchmark import run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.suite import default_suite
from agents.rl.policy import SB3Policy
from agents.rl.switched import SELECTED_AMPLITUDE_GUARD, SwitchedPolicy

pols = dict(standard_policies(include=["feedback"]))
for name, path in [
    ("e128_0", "docs/rl_study/probes/dagger_episodes128/seed0/student_3.zip"),
    ("e128_1", "docs/rl_study/probes/dagger_episodes128/seed1/student_3.zip"),
    ("old_0", "docs/rl_study/dagger/history_seed0/best_model.zip"),
    ("old_1", "docs/rl_study/dagger/history_seed1/best_model.zip"),
]:
    pols[name] = SwitchedPolicy(
        SB3Policy.load(path), 20, bumpless=True, amplitude_guard=SELECTED_AMPLITUDE_GUARD
    )
res, _ = run_benchmark(pols, default_suite(), command="scratch", replicates=1, workers=1)
for n, r in res["results"].items():
    print(
        n,
        round(r["overall"]["mean_abs_error"], 4),
        r["overall"]["collisions"],
        round(r["overall"]["control_changes"], 1),
    )
