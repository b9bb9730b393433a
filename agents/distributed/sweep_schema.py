"""The sweep file's JSON Schema (the format: docs/agents_design.md, section
``agents/distributed/sweep.py``), checked with ``jsonschema``; the rules that need more than one
key, a file or the hyperparameter parser are in :mod:`agents.distributed.sweep_spec`."""

from __future__ import annotations

from typing import Any

import jsonschema

from agents.benchmarking.registry import BASELINE_NAMES
from vibrobot_env.errors import UserInputError

__all__ = ["SWEEP_SCHEMA", "TRAIN_DEFAULTS", "check_sweep_schema"]

#: ``train`` keys and their defaults.
TRAIN_DEFAULTS = {"eval_freq": 0, "n_eval_episodes": 8, "checkpoint_freq": 0, "threads": 1}

_NUMBER = {  # a count; YAML reads ``1e6`` as a string, so numeric strings are numbers too
    "anyOf": [
        {"type": "number"},
        {"type": "string", "pattern": r"^\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*$"},
    ]
}
_SEEDS = {
    "anyOf": [
        {"type": "integer", "minimum": 1},
        {"type": "array", "minItems": 1, "uniqueItems": True, "items": {"type": "integer"}},
    ]
}
_HYPERPARAMS = {"type": ["string", "object"]}  # a zoo file (path or packaged name) or an entry


def _block(properties: dict[str, Any], **more: Any) -> dict[str, Any]:
    return {"type": ["object", "null"], "additionalProperties": False, "properties": properties, **more}


#: The sweep file's JSON Schema (the format: docs/agents_design.md);
#: the rules that need more than one key, a file or the hyperparameter parser are in code.
SWEEP_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "name": {"type": "string", "pattern": r"^[A-Za-z0-9_-][A-Za-z0-9._-]*$"},
        "algorithms": {
            "type": "object",
            "minProperties": 1,
            "propertyNames": {"pattern": r"^[A-Za-z0-9_-]+$"},
            "additionalProperties": {
                "type": "object",
                "additionalProperties": False,
                "required": ["hyperparams"],
                "properties": {
                    "hyperparams": _HYPERPARAMS,
                    "algo": {"type": ["string", "null"]},
                    "seeds": _SEEDS,
                    "n_timesteps": {"anyOf": [_NUMBER, {"type": "null"}]},
                },
            },
        },
        "results_dir": {"type": ["string", "null"], "pattern": r"\S"},
        "hyperparams": _HYPERPARAMS,
        "env_id": {"type": "string"},
        "n_timesteps": {"anyOf": [_NUMBER, {"type": "null"}]},
        "seeds": _SEEDS,
        "grid": {
            "type": ["object", "null"],
            "additionalProperties": {"type": "array", "minItems": 1},
        },
        "env_settings": {"type": ["object", "null"], "additionalProperties": {"type": ["object", "null"]}},
        "train": _block({key: _NUMBER for key in TRAIN_DEFAULTS}),
        "benchmark": _block(
            {
                "suite": {"type": ["string", "null"]},  # default, quick or a suite YAML path
                "baselines": {"type": ["array", "null"], "items": {"enum": list(BASELINE_NAMES)}},
            }
        ),
        "resources": _block(
            {
                "cpus_per_trial": {"type": "number", "exclusiveMinimum": 0},
                "max_concurrent": {"type": ["integer", "null"], "minimum": 1},
            }
        ),
        "failure": _block({"max_failures": {"type": "integer", "minimum": -1}}),  # -1: retry forever
    },
}
jsonschema.Draft202012Validator.check_schema(SWEEP_SCHEMA)
_VALIDATOR = jsonschema.Draft202012Validator(SWEEP_SCHEMA)


def check_sweep_schema(data: Any) -> None:
    """``UserInputError`` naming the key if ``data`` does not follow :data:`SWEEP_SCHEMA`."""
    error = jsonschema.exceptions.best_match(_VALIDATOR.iter_errors(data))
    if error is not None:
        where = ".".join(str(k) for k in error.absolute_path)
        raise UserInputError(f"sweep key {where!r}: {error.message}" if where else f"sweep: {error.message}")
