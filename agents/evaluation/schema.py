"""The JSON Schema of the benchmark results (``results.json``), checked with ``jsonschema``.

The layout is described in :mod:`agents.evaluation.benchmark` (module docstring).
"""

from __future__ import annotations

import json
from typing import Any

__all__ = ["JSON_SCHEMA", "METRICS", "METRIC_AGGREGATES", "SCHEMA_VERSION", "validate_results"]

SCHEMA_VERSION = 2  # 2: VibroBot-v1, collisions and max_deflection
#: Metrics reported per policy and group (see :mod:`agents.evaluation.benchmark`).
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
_METRIC_BLOCK = {
    "type": "object",
    "required": [*METRICS, "n_episodes"],
    "properties": {**{m: _NUM for m in METRICS}, "n_episodes": {"type": "integer"}},
}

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
        "results",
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
            "required": [
                "name",
                "v_top",
                "v_range",
                "range_fraction",
                "settle_band",
                "steady_window",
                "phase_change_tol",
                "seed_base",
                "groups",
            ],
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
                            "kind": {"enum": ["constant", "steps"]},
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
        "ratio_to_averaged": {
            "type": "object",
            "additionalProperties": {"type": "object", "additionalProperties": _NUM_OR_NULL},
        },
        "ratio_to_oracle": {
            "type": "object",
            "additionalProperties": {"type": "object", "additionalProperties": _NUM_OR_NULL},
        },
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
