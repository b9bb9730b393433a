"""Wall and CPU time of ``vibrobot benchmark`` against its targets (issue 19), in one run.

The targets: ``vibrobot benchmark --quick`` under 1 minute, the full benchmark (the default
suite ``configs/benchmark/full.yaml``, ``--replicates 2``, every row with both MPC rows) in at
most 10 minutes, both on 2 cores.  This script times them; no test does (a timed test fails
on a loaded machine and passes on a fast one, so it catches nothing).

For each run it prints the wall time, the CPU time of the command and its worker processes,
the load average before and after (another job on the cores stretches the wall time; the
CPU time it does not), each row's share (``wall_time_s`` of ``results.json``: with workers,
the sum of the row's runs), and whether the target is met.  Exit status 1 if one is missed.

Usage: ``python scripts/bench_benchmark.py [--full] [--workers N] [--keep DIR]`` (``--quick`` always
runs; ``--full`` adds the full benchmark, about 8 minutes on 2 idle cores).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Target wall times [s] on 2 cores (issue 19).
TARGETS = {"quick": 60.0, "full": 600.0}


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_run(name: str, extra: list[str], workers: int | None, keep: Path | None) -> bool:
    with tempfile.TemporaryDirectory() as tmp:
        out = str(keep / name) if keep is not None else tmp
        cmd = [sys.executable, "-m", "vibrobot_cli", "benchmark", "--no-plots", "--out", out, *extra]
        if workers is not None:
            cmd += ["--workers", str(workers)]
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        load_before = os.getloadavg()
        cpu0, t0 = children_cpu(), time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
        wall, cpu = time.perf_counter() - t0, children_cpu() - cpu0
        load_after = os.getloadavg()
        data = json.loads((Path(out) / "results.json").read_text())
    met = wall <= TARGETS[name]
    print(f"{name}: {' '.join(cmd[2:])}")
    print(
        f"  wall {wall:.1f} s (target <= {TARGETS[name]:.0f} s: {'met' if met else 'NOT met'}), "
        f"CPU {cpu:.1f} s, load average {load_before[0]:.2f} before, {load_after[0]:.2f} after "
        f"({len(os.sched_getaffinity(0))} usable CPUs)"
    )
    rows = sorted(data["policies"].items(), key=lambda kv: -kv[1]["wall_time_s"])
    print("  rows (s): " + ", ".join(f"{n} {p['wall_time_s']:.1f}" for n, p in rows))
    return met


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="also time the full benchmark")
    parser.add_argument("--workers", type=int, default=None, help="vibrobot benchmark --workers")
    parser.add_argument("--keep", type=Path, default=None, help="keep the results in KEEP/quick, KEEP/full")
    args = parser.parse_args()
    ok = timed_run("quick", ["--quick"], args.workers, args.keep)
    if args.full:
        ok = timed_run("full", [], args.workers, args.keep) and ok
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
