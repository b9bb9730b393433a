"""The JSON Schema of the benchmark results (``results.json``), checked with ``jsonschema``.

The layout is described in :mod:`agents.benchmarking.benchmark` (module docstring).
"""

from __future__ import annotations

import json
from typing import Any

__all__ = [
    "JSON_SCHEMA",
    "METRICS",
    "METRIC_AGGREGATES",
    "NULLABLE_METRICS",
    "SCHEMA_VERSION",
    "SUITE_SETTINGS",
    "validate_results",
]

SCHEMA_VERSION = 3  # 2: VibroBot-v1, collisions and max_deflection; 3: replicates, CIs, comparisons
#: Metrics reported per policy and group (see :mod:`agents.benchmarking.benchmark`).
METRICS = (
    "mean_abs_error",
    "steady_state_error",
    "settling_time",
    "settled_fraction",
    "control_changes",
    "sign_changes",
    "collisions",
    "max_deflection",
)
#: How a metric goes from episodes to a group and from groups to "overall": the mean, except
#: ``collisions`` (episodes that ended at the envelope: a count) and ``max_deflection`` (the
#: largest |x2 - x1| in units of l).
METRIC_AGGREGATES = {"collisions": "sum", "max_deflection": "max"}

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
#: The settings of a suite record that make two runs' numbers comparable (besides its groups).
SUITE_SETTINGS = (
    "v_top",
    "v_range",
    "range_fraction",
    "settle_band",
    "steady_window",
    "phase_change_tol",
    "seed_base",
)
#: Metrics a group may leave undefined (null): the steady-state ones, for a group whose targets
#: never hold still (sinusoids).
NULLABLE_METRICS = ("steady_state_error", "settling_time", "settled_fraction")
_METRIC_BLOCK = {
    "type": "object",
    "required": [*METRICS, "n_episodes"],
    "properties": {
        **{m: (_NUM_OR_NULL if m in NULLABLE_METRICS else _NUM) for m in METRICS},
        "n_episodes": {"type": "integer"},
    },
}
_PAIR = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}
_STATISTICS = {
    "type": "object",
    "required": ["mean_abs_error_ci", "replicates", "collision_rate"],
    "properties": {
        "mean_abs_error_ci": {"type": "object", "required": ["overall"], "additionalProperties": _PAIR},
        "replicates": {
            "type": "object",
            "required": ["overall"],
            "additionalProperties": {
                "type": "object",
                "required": ["mean_abs_error", "standard_error", "collisions"],
                "properties": {
                    "mean_abs_error": {"type": "array", "items": _NUM, "minItems": 1},
                    "standard_error": {"type": "number", "minimum": 0},
                    "collisions": {"type": "array", "items": {"type": "integer"}, "minItems": 1},
                },
            },
        },
        "collision_rate": {
            "type": "object",
            "required": ["collisions", "episodes", "per_1000", "ci"],
            "properties": {"per_1000": _NUM, "ci": _PAIR, "episodes": {"type": "integer"}},
        },
    },
}
_COMPARISON = {
    "type": "object",
    "required": ["overall"],
    "additionalProperties": {
        "type": "object",
        "required": ["difference", "ci", "verdict"],
        "properties": {"difference": _NUM, "ci": _PAIR, "verdict": {"enum": ["lower", "higher", "tie"]}},
    },
}


def _map_of_maps(inner: dict[str, Any]) -> dict[str, Any]:
    """The schema of ``{name: {name: inner}}``."""
    return {"type": "object", "additionalProperties": {"type": "object", "additionalProperties": inner}}


#: JSON Schema (draft 2020-12) of the benchmark output.
JSON_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "vibrobot benchmark results",
    "type": "object",
    "required": [
        "schema",
        "schema_version",
        "created",
        "command",
        "wall_time_s",
        "suite",
        "policies",
        "replicates",
        "results",
        "statistics",
        "comparisons",
        "ratio_to_averaged",
        "targets",
        "episodes",
    ],
    "properties": {
        "schema": {"const": "vibrobot-benchmark"},
        "schema_version": {"const": SCHEMA_VERSION},
        "created": {"type": "string"},
        "command": {"type": "string"},
        "wall_time_s": _NUM,
        "suite": {
            "type": "object",
            "required": ["name", *SUITE_SETTINGS, "groups"],
            "properties": {
                "name": {"type": "string"},
                "v_top": _NUM,
                "v_range": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2},
                "groups": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "required": ["name", "kind", "plant", "n_episodes", "steps", "seed_offset"],
                        "properties": {
                            "kind": {"enum": ["constant", "steps", "ramp", "sine"]},
                            "plant": {"enum": ["nominal", "randomized"]},
                            "n_episodes": {"type": "integer"},
                            "steps": {"type": "integer"},
                        },
                    },
                },
            },
        },
        "policies": {
            "type": "object",
            "additionalProperties": {"type": "object", "required": ["description", "wall_time_s"]},
        },
        "results": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "required": ["overall"],
                "additionalProperties": _METRIC_BLOCK,
            },
        },
        "replicates": {
            "type": "object",
            "required": ["k", "perturbation", "perturbation_unit", "seed_base", "confidence"],
            "properties": {"k": {"type": "integer", "minimum": 1}, "perturbation": _NUM},
        },
        "statistics": {"type": "object", "additionalProperties": _STATISTICS},
        "comparisons": _map_of_maps(_COMPARISON),
        "ratio_to_averaged": _map_of_maps(_NUM_OR_NULL),
        "ratio_to_oracle": _map_of_maps(_NUM_OR_NULL),
        "targets": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "required": ["max_ratio", "ratio", "met"],
                "properties": {
                    "max_ratio": _NUM,
                    "ratio": _NUM_OR_NULL,
                    "met": {"type": ["boolean", "null"]},
                },
            },
        },
        "episodes": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "additionalProperties": {"type": "object", "required": ["label", "mean_abs_error", "params"]},
            },
        },
    },
}


def validate_results(data: dict[str, Any]) -> None:
    """Raise ``ValueError`` if ``data`` does not follow :data:`JSON_SCHEMA` (checked with
    ``jsonschema``; the message names the offending key) or holds a non-finite number."""
    import jsonschema

    try:
        json.dumps(data, allow_nan=False)
    except ValueError as err:
        raise ValueError(f"benchmark results are not plain JSON: {err}") from None
    error = jsonschema.exceptions.best_match(_VALIDATOR.iter_errors(data))
    if error is not None:
        where = ".".join(str(k) for k in error.absolute_path) or "<root>"
        raise ValueError(f"benchmark results, {where}: {error.message}")


def _validator() -> Any:
    import jsonschema

    jsonschema.Draft202012Validator.check_schema(JSON_SCHEMA)
    return jsonschema.Draft202012Validator(JSON_SCHEMA)


_VALIDATOR = _validator()
