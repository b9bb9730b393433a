"""The tracking benchmark: every policy on a fixed, seeded suite of scenarios on the exact plant.

Suite
-----
A suite (``configs/benchmark/*.yaml``, or :func:`default_suite`) is a list of *groups*; each
group runs ``n_episodes`` episodes of ``steps`` control intervals, all at once in one batched
:class:`~vibrobot_env.envs.VibroBotEngine`:

* ``kind: constant`` -- one constant target per episode, evenly spaced over the reachable
  range ``range_fraction * [v_min, v_max]`` of the nominal exact map (both directions),
  starting from rest;
* ``kind: steps`` -- piecewise-constant targets with ``n_changes`` changes in equal holds,
  including reversals (:func:`agents.scenarios.step_episodes`); ``fixed: true`` puts four
  hand-picked schedules first (full speed forwards <-> backwards, accelerations and
  decelerations without reversal);
* ``env_config`` (a YAML path, relative to the suite file) / ``env`` (inline overrides) set
  the plant: the nominal prototype by default, or e.g. ``configs/env/domain_randomized.yaml``,
  where every episode's eps, alpha, beta, delta are drawn from the episode's seed (and
  observation noise is added).

Episode ``j`` of a group is reset with ``seed = BENCHMARK_SEED + seed_offset + j``
(:data:`agents.scenarios.BENCHMARK_SEED` = 9_000_000; PPO training, its evaluation callback
and the feedback tuning use disjoint seeds), so the suite is identical for every policy and
every run.

Metrics (per episode, then averaged over a group's episodes)
-----------------------------------------------------------
With ``e_k = |v_k - r_k| / v_top`` (``v_k`` the interval's mean velocity, ``r_k`` its
target, ``v_top`` the env's top steady speed of the nominal plant):

* ``mean_abs_error``: mean of ``e_k`` over all steps (the headline number; it includes the
  transients after every target change, and the start from rest);
* ``steady_state_error``: mean of ``e_k`` over the last ``steady_window`` steps (at most a
  third) of every constant-target segment, averaged over segments;
* ``settling_time``: time (dimensionless) from a target change to the start of the final run
  of steps with ``e_k <= settle_band``, averaged over segments; a segment that ends outside
  the band counts with its full duration (so it is a lower bound) -- see
  ``settled_fraction``, the fraction of segments that did settle;
* ``control_changes``: number of steps whose command differs from the previous step's (phase
  command by more than ``phase_change_tol`` rad, or another detuning sign); ``sign_changes``
  counts the detuning-sign flips alone.

``overall`` is the unweighted mean of a metric over the groups; ``ratio_to_averaged`` divides
a policy's ``mean_abs_error`` by :class:`~agents.policies.AveragedModelController`'s.

JSON output (``schema_version`` 1)
---------------------------------
::

    {
      "schema": "vibrobot-benchmark", "schema_version": 1,
      "created": ISO time, "command": str, "wall_time_s": float,
      "suite": {"name": str, "source": path or null, "v_top": float, "v_range": [lo, hi],
                "range_fraction": float, "settle_band": float, "steady_window": int,
                "phase_change_tol": float, "seed_base": int,
                "groups": [{"name", "kind", "description", "plant": "nominal" | "randomized",
                            "n_episodes", "steps", "seed_offset", "env_overrides"}]},
      "policies": {name: {"description": str, "wall_time_s": float}},
      "results": {policy: {group or "overall": {"mean_abs_error", "steady_state_error",
                                                 "settling_time", "settled_fraction",
                                                 "control_changes", "sign_changes",
                                                 "n_episodes"}}},
      "ratio_to_averaged": {policy: {group or "overall": float}},
      "targets": {"ppo": {"max_ratio": 0.6, "ratio": float | null, "met": bool | null},
                  "feedback": {"max_ratio": 0.5, "ratio": float | null, "met": bool | null}},
      "episodes": {policy: {group: {"label": [str], "mean_abs_error": [float],
                                    "params": [{"eps", "alpha", "beta", "delta"}]}}}
    }

:data:`JSON_SCHEMA` is the same as a JSON Schema document (checked by the tests).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation import (
    PHASE_CHANGE_TOL,
    SETTLE_BAND,
    STEADY_WINDOW,
    Episode,
    Rollout,
    rollout,
    tracking_metrics,
)
from agents.scenarios import BENCHMARK_SEED, constant_episodes, step_episodes
from vibrobot_env.config import load_config, make_config

__all__ = ["JSON_SCHEMA", "METRICS", "TARGETS", "Group", "Suite", "default_suite",
           "load_suite", "plot_results", "results_table", "run_benchmark", "validate_results"]

SCHEMA_VERSION = 1
#: Metrics reported per policy and group (see the module docstring).
METRICS = ("mean_abs_error", "steady_state_error", "settling_time", "settled_fraction",
           "control_changes", "sign_changes")
#: The project's targets: policy -> largest allowed mean_abs_error ratio to the averaged model.
TARGETS = {"ppo": 0.6, "feedback": 0.5}


@dataclass
class Group:
    """One scenario group (see the module docstring)."""

    name: str
    kind: str = "constant"
    n_episodes: int = 16
    steps: int = 100
    seed_offset: int = 0
    n_changes: int = 3
    reversal_probability: float = 0.5
    fixed: bool = False
    env_overrides: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("constant", "steps"):
            raise ValueError(f"group {self.name!r}: kind must be 'constant' or 'steps', got "
                             f"{self.kind!r}")
        if int(self.n_episodes) < 1 or int(self.steps) < 1:
            raise ValueError(f"group {self.name!r}: n_episodes and steps must be >= 1")
        self.n_episodes, self.steps = int(self.n_episodes), int(self.steps)

    @property
    def config(self) -> dict[str, Any]:
        return make_config(self.env_overrides)

    @property
    def randomized(self) -> bool:
        return any(v is not None for v in self.config["domain_randomization"].values())

    def episodes(self, v_range: tuple[float, float], seed_base: int = BENCHMARK_SEED
                 ) -> list[Episode]:
        seed = seed_base + self.seed_offset
        lo, hi = v_range
        if self.kind == "constant":
            if self.n_episodes == 1:
                return constant_episodes([0.5 * hi], seed)
            return constant_episodes(np.linspace(lo, hi, self.n_episodes), seed)
        fixed = [[hi, lo, 0.5 * hi, 0.5 * lo], [lo, hi, lo / 3, hi / 3],
                 [hi / 3, hi, hi / 3, 0.0], [lo / 3, lo, 0.0, hi / 3]] if self.fixed else None
        fixed = [f[: self.n_changes + 1] for f in fixed] if fixed else None
        return step_episodes(self.n_episodes, seed, v_range, self.steps, self.n_changes,
                             self.reversal_probability, fixed=fixed)


@dataclass
class Suite:
    """A benchmark suite: groups plus metric settings."""

    name: str
    groups: list[Group]
    range_fraction: float = 0.9
    settle_band: float = SETTLE_BAND
    steady_window: int = STEADY_WINDOW
    phase_change_tol: float = PHASE_CHANGE_TOL
    seed_base: int = BENCHMARK_SEED
    source: str | None = None


def _dr_overrides() -> dict[str, Any]:
    path = Path(__file__).resolve().parents[1] / "configs" / "env" / "domain_randomized.yaml"
    if path.exists():
        return _yaml_env(path)
    return {"domain_randomization": {"eps": [0.042, 0.063], "alpha": [0.38, 0.45],
                                     "beta": [3.5, 5.3], "delta": [0.8, 1.2]},
            "observation_noise": {"velocity": 0.01, "amplitude": 0.01}}


def _yaml_env(path: Path) -> dict[str, Any]:
    import yaml

    load_config(path)  # validates, with the file name in errors
    data = yaml.safe_load(path.read_text()) or {}
    return dict(data.get("env", data) or {})


def default_suite(quick: bool = False) -> Suite:
    """The built-in suite (same as ``configs/benchmark/default.yaml`` / ``quick.yaml``)."""
    k = (6, 6) if quick else (24, 48)
    fixed = not quick     # the quick suite draws all its schedules (the fixed four are the hardest)
    dr = _dr_overrides()
    return Suite("quick" if quick else "default", [
        Group("constant", "constant", k[0], 100, 0,
              description="constant targets across the reachable range, nominal plant"),
        Group("steps", "steps", k[1], 200, 1000, fixed=fixed,
              description="3 step changes incl. reversals, nominal plant"),
        Group("constant_dr", "constant", k[0], 100, 2000, env_overrides=dr,
              description="constant targets, domain-randomized plant (held-out seeds)"),
        Group("steps_dr", "steps", k[1], 200, 3000, fixed=fixed, env_overrides=dr,
              description="step changes, domain-randomized plant (held-out seeds)"),
    ])


def load_suite(path: str | Path) -> Suite:
    """Read a suite YAML (see ``configs/benchmark/default.yaml``)."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ValueError(f"cannot read benchmark suite {str(path)!r}: {err}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"benchmark suite {str(path)!r} is not valid YAML: {err}") from None
    if not isinstance(data, dict) or not isinstance(data.get("groups"), list) or not data["groups"]:
        raise ValueError(f"benchmark suite {str(path)!r} needs a non-empty list 'groups'")
    known = {"name", "kind", "n_episodes", "steps", "seed_offset", "n_changes",
             "reversal_probability", "fixed", "env", "env_config", "description"}
    groups = []
    for g in data["groups"]:
        if not isinstance(g, dict) or "name" not in g:
            raise ValueError(f"benchmark suite {str(path)!r}: every group needs a name, got {g!r}")
        unknown = set(g) - known
        if unknown:
            raise ValueError(f"benchmark suite {str(path)!r}, group {g['name']!r}: unknown "
                             f"key(s) {sorted(unknown)}; known: {sorted(known)}")
        env: dict[str, Any] = {}
        if g.get("env_config"):
            env = _yaml_env(path.parent / g["env_config"])
        if g.get("env"):
            from agents.ppo import _deep_merge

            env = _deep_merge(env, g["env"])
        kw = {k: v for k, v in g.items() if k not in ("env", "env_config")}
        try:
            group = Group(**kw, env_overrides=env)
            group.config  # noqa: B018 - validate the env overrides now
        except (TypeError, ValueError) as err:
            raise ValueError(f"benchmark suite {str(path)!r}, group {g['name']!r}: {err}") \
                from None
        groups.append(group)
    top = {k: data[k] for k in ("range_fraction", "settle_band", "steady_window",
                                "phase_change_tol", "seed_base") if k in data}
    return Suite(str(data.get("name", path.stem)), groups, **top, source=str(path))


# ============================================================================ running
def _v_range(suite: Suite) -> tuple[float, tuple[float, float]]:
    from vibrobot_env.envs import VibroBotEngine

    core = VibroBotEngine(1, None)
    sc = core.scales
    return float(sc.velocity), (suite.range_fraction * sc.v_min, suite.range_fraction * sc.v_max)


def run_benchmark(policies: dict[str, Any], suite: Suite | None = None, command: str = "",
                  progress: Any = None) -> tuple[dict[str, Any], dict[str, dict[str, Rollout]]]:
    """Run every policy on every group; returns ``(results JSON dict, rollouts)``.

    ``policies`` maps names to objects with the SB3 ``predict`` interface.  ``progress``, if
    given, is called as ``progress(policy_name, group_name)`` before each run.
    """
    suite = default_suite() if suite is None else suite
    t0 = time.perf_counter()
    v_top, v_range = _v_range(suite)
    groups = [(g, g.episodes(v_range, suite.seed_base)) for g in suite.groups]
    results: dict[str, Any] = {}
    episodes_out: dict[str, Any] = {}
    pol_info: dict[str, Any] = {}
    rollouts: dict[str, dict[str, Rollout]] = {}
    for pname, policy in policies.items():
        t_p = time.perf_counter()
        results[pname], episodes_out[pname], rollouts[pname] = {}, {}, {}
        for group, episodes in groups:
            if progress is not None:
                progress(pname, group.name)
            ro = rollout(policy, episodes, group.config, steps=group.steps)
            m = tracking_metrics(ro, suite.settle_band, suite.steady_window,
                                 suite.phase_change_tol)
            res = {k: float(np.mean(m[k])) for k in METRICS}
            res["n_episodes"] = len(episodes)
            results[pname][group.name] = res
            episodes_out[pname][group.name] = {
                "label": [e.label for e in episodes],
                "mean_abs_error": [float(x) for x in m["mean_abs_error"]],
                "params": [{"eps": p.eps, "alpha": p.alpha, "beta": p.beta, "delta": p.delta}
                           for p in ro.params],
            }
            rollouts[pname][group.name] = ro
        results[pname]["overall"] = {k: float(np.mean([results[pname][g.name][k]
                                                       for g in suite.groups]))
                                     for k in METRICS}
        results[pname]["overall"]["n_episodes"] = sum(len(e) for _, e in groups)
        pol_info[pname] = {"description": repr(policy),
                           "wall_time_s": round(time.perf_counter() - t_p, 3)}
    ratios: dict[str, Any] = {}
    ref = results.get("averaged")
    if ref is not None:
        for pname, res in results.items():
            ratios[pname] = {k: (res[k]["mean_abs_error"] / ref[k]["mean_abs_error"]
                                 if ref[k]["mean_abs_error"] > 0 else None) for k in res}
    targets = {}
    for pname, limit in TARGETS.items():
        r = ratios.get(pname, {}).get("overall")
        targets[pname] = {"max_ratio": limit, "ratio": r,
                          "met": None if r is None else bool(r <= limit)}
    out = {
        "schema": "vibrobot-benchmark",
        "schema_version": SCHEMA_VERSION,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": command,
        "wall_time_s": round(time.perf_counter() - t0, 3),
        "suite": {
            "name": suite.name, "source": suite.source, "v_top": v_top,
            "v_range": [float(v_range[0]), float(v_range[1])],
            "range_fraction": suite.range_fraction, "settle_band": suite.settle_band,
            "steady_window": suite.steady_window, "phase_change_tol": suite.phase_change_tol,
            "seed_base": suite.seed_base,
            "groups": [{"name": g.name, "kind": g.kind, "description": g.description,
                        "plant": "randomized" if g.randomized else "nominal",
                        "n_episodes": g.n_episodes, "steps": g.steps,
                        "seed_offset": g.seed_offset, "env_overrides": g.env_overrides}
                       for g in suite.groups],
        },
        "policies": pol_info,
        "results": results,
        "ratio_to_averaged": ratios,
        "targets": targets,
        "episodes": episodes_out,
    }
    validate_results(out)
    return out, rollouts


# ============================================================================ JSON schema
_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_METRIC_BLOCK = {"type": "object",
                 "required": [*METRICS, "n_episodes"],
                 "properties": {**{m: _NUM for m in METRICS}, "n_episodes": {"type": "integer"}}}

#: JSON Schema (draft 2020-12) of the benchmark output.
JSON_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "vibrobot benchmark results",
    "type": "object",
    "required": ["schema", "schema_version", "created", "command", "wall_time_s", "suite",
                 "policies", "results", "ratio_to_averaged", "targets", "episodes"],
    "properties": {
        "schema": {"const": "vibrobot-benchmark"},
        "schema_version": {"const": SCHEMA_VERSION},
        "created": {"type": "string"},
        "command": {"type": "string"},
        "wall_time_s": _NUM,
        "suite": {
            "type": "object",
            "required": ["name", "v_top", "v_range", "range_fraction", "settle_band",
                         "steady_window", "phase_change_tol", "seed_base", "groups"],
            "properties": {
                "name": {"type": "string"},
                "v_top": _NUM,
                "v_range": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2},
                "groups": {"type": "array", "items": {
                    "type": "object",
                    "required": ["name", "kind", "plant", "n_episodes", "steps", "seed_offset"],
                    "properties": {"kind": {"enum": ["constant", "steps"]},
                                   "plant": {"enum": ["nominal", "randomized"]},
                                   "n_episodes": {"type": "integer"},
                                   "steps": {"type": "integer"}}}},
            },
        },
        "policies": {"type": "object", "additionalProperties": {
            "type": "object", "required": ["description", "wall_time_s"]}},
        "results": {"type": "object", "additionalProperties": {
            "type": "object", "required": ["overall"], "additionalProperties": _METRIC_BLOCK}},
        "ratio_to_averaged": {"type": "object", "additionalProperties": {
            "type": "object", "additionalProperties": _NUM_OR_NULL}},
        "targets": {"type": "object", "additionalProperties": {
            "type": "object", "required": ["max_ratio", "ratio", "met"],
            "properties": {"max_ratio": _NUM, "ratio": _NUM_OR_NULL,
                           "met": {"type": ["boolean", "null"]}}}},
        "episodes": {"type": "object", "additionalProperties": {
            "type": "object", "additionalProperties": {
                "type": "object", "required": ["label", "mean_abs_error", "params"]}}},
    },
}


def _check(value: Any, schema: dict[str, Any], where: str) -> None:
    """A small validator for the subset of JSON Schema used in :data:`JSON_SCHEMA`."""
    types = schema.get("type")
    if types is not None:
        names = [types] if isinstance(types, str) else types
        py = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None),
              "integer": int, "number": (int, float)}
        ok = any(isinstance(value, py[t]) and not (t in ("integer", "number")
                                                   and isinstance(value, bool))
                 for t in names)
        if not ok:
            raise ValueError(f"{where}: expected {types}, got {type(value).__name__}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{where}: non-finite number {value!r}")
    if "const" in schema and value != schema["const"]:
        raise ValueError(f"{where}: expected {schema['const']!r}, got {value!r}")
    if "enum" in schema and value not in schema["enum"]:
        raise ValueError(f"{where}: {value!r} not in {schema['enum']}")
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                raise ValueError(f"{where}: missing key {key!r}")
        props = schema.get("properties", {})
        for key, sub in value.items():
            if key in props:
                _check(sub, props[key], f"{where}.{key}")
            elif "additionalProperties" in schema:
                _check(sub, schema["additionalProperties"], f"{where}.{key}")
    if isinstance(value, list):
        if "minItems" in schema and len(value) < schema["minItems"]:
            raise ValueError(f"{where}: fewer than {schema['minItems']} items")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            raise ValueError(f"{where}: more than {schema['maxItems']} items")
        if "items" in schema:
            for i, sub in enumerate(value):
                _check(sub, schema["items"], f"{where}[{i}]")


def validate_results(data: dict[str, Any]) -> None:
    """Raise ``ValueError`` if ``data`` does not follow :data:`JSON_SCHEMA`."""
    _check(data, JSON_SCHEMA, "benchmark")


# ============================================================================ output
def results_table(data: dict[str, Any]) -> Any:
    """A rich Table: one row per policy and group (+ overall)."""
    from rich.table import Table

    suite = data["suite"]
    table = Table(title=f"vibrobot benchmark '{suite['name']}' (v_top = {suite['v_top']:.3f}; "
                  f"errors / v_top; settling band {suite['settle_band']:g})")
    for col, just in (("policy", "left"), ("group", "left"), ("mean |e|", "right"),
                      ("x averaged", "right"), ("steady |e|", "right"), ("settle t", "right"),
                      ("settled", "right"), ("changes", "right"), ("sign flips", "right")):
        table.add_column(col, justify=just)
    groups = [g["name"] for g in suite["groups"]] + ["overall"]
    for pi, (pname, res) in enumerate(data["results"].items()):
        for gi, gname in enumerate(groups):
            r = res[gname]
            ratio = data["ratio_to_averaged"].get(pname, {}).get(gname)
            style = "bold" if gname == "overall" else None
            table.add_row(pname if gi == 0 else "", gname, f"{r['mean_abs_error']:.4f}",
                          "" if ratio is None else f"{ratio:.2f}",
                          f"{r['steady_state_error']:.4f}", f"{r['settling_time']:.0f}",
                          f"{100 * r['settled_fraction']:.0f}%", f"{r['control_changes']:.1f}",
                          f"{r['sign_changes']:.1f}", style=style,
                          end_section=gi == len(groups) - 1 and pi < len(data["results"]) - 1)
    return table


def plot_results(rollouts: dict[str, dict[str, Rollout]], data: dict[str, Any],
                 out_dir: str | Path) -> list[Path]:
    """PNG plots: per policy ``velocity_<policy>.png`` (steady velocity vs target for the
    constant groups, velocity and target vs time for the first episodes of the step groups),
    and ``steady_velocity_vs_target.png`` comparing all policies.  Returns the paths written
    (none without matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    window = int(data["suite"]["steady_window"])
    written = []
    groups = data["suite"]["groups"]
    for pname, by_group in rollouts.items():
        n = len(groups)
        cols = 2
        rows = math.ceil(n / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(11, 3.6 * rows), squeeze=False)
        for ax, g in zip(axes.flat, groups, strict=False):
            ro = by_group[g["name"]]
            r = data["results"][pname][g["name"]]
            if g["kind"] == "constant":
                tgt = ro.target[:, -1]
                v = ro.velocity[:, -window:].mean(axis=1)
                lim = [min(tgt.min(), v.min()) - 0.2, max(tgt.max(), v.max()) + 0.2]
                ax.plot(lim, lim, color="gray", lw=0.8, ls="--", label="v = target")
                ax.plot(tgt, v, "o", ms=4, label=f"steady mean velocity (last {window} steps)")
                ax.set_xlabel("target velocity")
                ax.set_ylabel("mean velocity")
            else:
                k = min(2, ro.n_episodes)
                t = np.arange(ro.velocity.shape[1])
                for i in range(k):
                    line, = ax.plot(t, ro.velocity[i], lw=1.2, label=f"velocity, episode {i}")
                    ax.plot(t, ro.target[i], ls="--", lw=1.0, color=line.get_color(),
                            label=f"target, episode {i}")
                ax.set_xlabel("control step")
                ax.set_ylabel("mean velocity per interval")
            ax.set_title(f"{g['name']} ({g['plant']}): mean |e| = {r['mean_abs_error']:.3f}",
                         fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        fig.suptitle(f"{pname}: mean velocity vs target")
        fig.tight_layout()
        path = out / f"velocity_{pname}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    const = [g["name"] for g in groups if g["kind"] == "constant"]
    if const:
        fig, axes = plt.subplots(1, len(const), figsize=(5.5 * len(const), 4.5), squeeze=False)
        for ax, gname in zip(axes.flat, const, strict=True):
            lim = None
            for pname, by_group in rollouts.items():
                ro = by_group[gname]
                tgt = ro.target[:, -1]
                v = ro.velocity[:, -window:].mean(axis=1)
                order = np.argsort(tgt)
                ax.plot(tgt[order], v[order], "o-", ms=3, lw=1, label=pname)
                lim = [tgt.min(), tgt.max()] if lim is None else lim
            ax.plot(lim, lim, color="gray", lw=0.8, ls="--")
            ax.set_xlabel("target velocity")
            ax.set_ylabel("steady mean velocity")
            ax.set_title(gname)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = out / "steady_velocity_vs_target.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def standard_policies(ppo_path: str | Path | None = None, include: list[str] | None = None,
                      seed: int = 0) -> dict[str, Any]:
    """The benchmark's policies for the nominal prototype env: averaged, exact_map, feedback,
    feedback_averaged (feedback on the averaged-model feedforward), ppo (if ``ppo_path``
    exists), random, constant.  ``include`` selects a subset by name."""
    from agents.policies import (
        AveragedModelController,
        ConstantPolicy,
        ExactMapController,
        FeedbackController,
        RandomPolicy,
    )
    from vibrobot_env.envs import VibroBotEngine

    core = VibroBotEngine(1, None)
    makers = {
        "averaged": lambda: AveragedModelController.from_env(core),
        "exact_map": lambda: ExactMapController.from_env(core),
        "feedback": lambda: FeedbackController.from_env(core),
        "feedback_averaged": lambda: FeedbackController.from_env(core, feedforward="averaged"),
        "ppo": None,
        "random": lambda: RandomPolicy(seed),
        "constant": lambda: ConstantPolicy(),
    }
    if ppo_path is not None:
        from agents.ppo import PPOPolicy

        makers["ppo"] = lambda: PPOPolicy.load(ppo_path, v_top=core.scales.velocity)
    names = list(makers) if include is None else list(include)
    unknown = [n for n in names if n not in makers]
    if unknown:
        raise ValueError(f"unknown policy name(s) {unknown}; known: {list(makers)}")
    return {n: makers[n]() for n in names if makers[n] is not None}
