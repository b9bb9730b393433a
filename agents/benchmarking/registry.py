"""The one registry of named policies: the benchmark's line-up and the sweep's baselines.

:data:`POLICY_NAMES` lists every name :func:`standard_policies` knows, in the benchmark's
order; :data:`BASELINE_NAMES` are the ones that need no trained model (the sweep's
``benchmark.baselines`` choose among them).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from agents.controllers import (
    AveragedModelController,
    ConstantPolicy,
    CorrectedAveragedController,
    ExactMapController,
    FeedbackController,
    RandomPolicy,
)
from agents.controllers.averaged_mpc import DEFAULT_SETTINGS as AVERAGED_MPC_SETTINGS
from agents.controllers.averaged_mpc import AveragedMPCController
from agents.controllers.corrected_mpc import CORRECTED_MPC_SETTINGS, CorrectedMPCController
from agents.controllers.mpc_common import MPCSettings, quick_settings
from agents.controllers.mpc_oracle import MPCOracle
from agents.evaluation.rollout import EngineBound
from agents.rl.ensemble import load_trained_policy
from agents.rl.switched import (
    SELECTED_AMPLITUDE_GUARD,
    SELECTED_BUMPLESS,
    SELECTED_DISTILLED,
    SELECTED_ENSEMBLE,
    SELECTED_TRANSIENT_STEPS,
    SwitchedPolicy,
)
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import packaged_file

__all__ = [
    "BASELINE_NAMES",
    "POLICY_NAMES",
    "PREDICTIVE_NAMES",
    "SWITCHED_SELECTIONS",
    "TRAINED_NAMES",
    "packaged_models",
    "standard_policies",
]

#: The trained policies (a model file each; the RL study's selected models by default).
TRAINED_NAMES = (
    "ppo",
    "ppo_memory",
    "sac",
    "ppo_residual",
    "ppo_large",
    "ppo_memory_large",
    "dagger",
    "switched",
    "switched_ensemble",
    "distilled",
    "switched_distilled",
)
#: The model-predictive rows: minutes, not seconds, on the suite (``vibrobot benchmark --no-mpc``).
PREDICTIVE_NAMES = ("averaged_mpc", "corrected_mpc", "oracle")
#: Every policy name, in the benchmark's order.
POLICY_NAMES = (
    "averaged",
    "corrected",
    "exact_map",
    "feedback",
    "feedback_averaged",
    *TRAINED_NAMES,
    "random",
    "constant",
    *PREDICTIVE_NAMES,
)
#: Trained rows whose packaged model is not ``<name>.zip``: the switched row runs the DAgger
#: student (:class:`agents.rl.switched.SwitchedPolicy` around it), the switched ensemble the
#: folder of its students (:class:`agents.rl.ensemble.EnsemblePolicy`, the same switch), the
#: switched distilled row the student distilled from that ensemble (``distilled.zip``).
PACKAGED_MODEL_OF = {
    "switched": "dagger.zip",
    "switched_ensemble": "dagger_ensemble",
    "switched_distilled": "distilled.zip",
}
#: The trained rows that switch their model with the feedback controller, and their settings
#: (each chosen on the tuning scenarios by scripts/switched_student.py).
SWITCHED_SELECTIONS = {
    "switched": {
        "transient_steps": SELECTED_TRANSIENT_STEPS,
        "bumpless": SELECTED_BUMPLESS,
        "amplitude_guard": SELECTED_AMPLITUDE_GUARD,
    },
    "switched_ensemble": SELECTED_ENSEMBLE,
    "switched_distilled": SELECTED_DISTILLED,
}
#: The policies that need no trained model.
BASELINE_NAMES = tuple(n for n in POLICY_NAMES if n not in TRAINED_NAMES)


def packaged_models() -> dict[str, Any]:
    """The trained models shipped in ``agents/pretrained/`` (``<name>.zip`` for each of
    :data:`TRAINED_NAMES` unless :data:`PACKAGED_MODEL_OF` names another file or an ensemble's
    folder; the RL study's selections), those present."""

    found = {
        name: packaged_file("agents", "pretrained", PACKAGED_MODEL_OF.get(name, f"{name}.zip"))
        for name in TRAINED_NAMES
    }
    return {name: path for name, path in found.items() if path.exists()}


def _quick_oracle(engine: Any) -> MPCOracle:
    """The oracle with the lighter search of ``--quick``
    (:data:`agents.controllers.mpc_common.QUICK_SEARCH`)."""
    return MPCOracle.from_engine(engine, settings=quick_settings(MPCSettings()))


def _makers(models: dict[str, Any], seed: int, quick_mpc: bool) -> dict[str, Callable[[], Any] | None]:

    core = VibroBotEngine(1, None)
    if quick_mpc:
        mpc_settings = quick_settings(AVERAGED_MPC_SETTINGS)
        corrected_settings = quick_settings(CORRECTED_MPC_SETTINGS)
        oracle = EngineBound(_quick_oracle, "MPCOracle (exact plant, privileged state; quick search)")
    else:
        mpc_settings = AVERAGED_MPC_SETTINGS
        corrected_settings = CORRECTED_MPC_SETTINGS
        oracle = EngineBound(MPCOracle.from_engine, "MPCOracle (exact plant, privileged state)")
    makers: dict[str, Callable[[], Any] | None] = {
        "averaged": lambda: AveragedModelController.from_env(core),
        "corrected": lambda: CorrectedAveragedController.from_env(core),
        "exact_map": lambda: ExactMapController.from_env(core),
        "feedback": lambda: FeedbackController.from_env(core),
        "feedback_averaged": lambda: FeedbackController.from_env(core, feedforward="averaged"),
        "ppo": None,
        "ppo_memory": None,
        "sac": None,
        "ppo_residual": None,
        "ppo_large": None,
        "ppo_memory_large": None,
        "dagger": None,
        "switched": None,
        "switched_ensemble": None,
        "distilled": None,
        "switched_distilled": None,
        "random": lambda: RandomPolicy(seed),
        "constant": lambda: ConstantPolicy(),
        "averaged_mpc": lambda: AveragedMPCController(
            core.params, v_top=core.scales.velocity, settings=mpc_settings
        ),
        "corrected_mpc": lambda: CorrectedMPCController(
            core.params, v_top=core.scales.velocity, settings=corrected_settings
        ),
        "oracle": lambda: oracle,
    }
    if models:
        for name, path in models.items():
            makers[name] = lambda path=path: load_trained_policy(path, v_top=core.scales.velocity)
        for name, selection in SWITCHED_SELECTIONS.items():
            if name in models:
                makers[name] = lambda path=models[name], selection=selection: SwitchedPolicy(
                    load_trained_policy(path, v_top=core.scales.velocity), **selection
                )
    assert tuple(makers) == POLICY_NAMES
    return makers


def standard_policies(
    ppo_path: str | os.PathLike[str] | None = None,
    include: list[str] | None = None,
    seed: int = 0,
    models: dict[str, str | os.PathLike[str]] | None = None,
    quick_mpc: bool = False,
) -> dict[str, Any]:
    """The benchmark's policies for the nominal prototype env: averaged, exact_map, feedback,
    feedback_averaged (feedback on the averaged-model feedforward), the trained ones of
    ``models`` (name in :data:`TRAINED_NAMES` -> model file; ``ppo_path`` is ``models["ppo"]``),
    random, constant and the two MPC rows.  ``include`` selects a subset by name
    (``ValueError`` for a name not in :data:`POLICY_NAMES`).  ``quick_mpc``: the two MPC rows
    with the lighter plan search of ``vibrobot benchmark --quick``
    (:func:`agents.controllers.mpc_common.quick_settings`)."""
    names = list(POLICY_NAMES) if include is None else list(include)
    unknown = [n for n in names if n not in POLICY_NAMES]
    if unknown:
        raise UserInputError(f"unknown policy name(s) {unknown}; known: {list(POLICY_NAMES)}")
    models = dict(models or {})
    bad = [n for n in models if n not in TRAINED_NAMES]
    if bad:
        raise UserInputError(f"models for unknown trained policy name(s) {bad}; known: {list(TRAINED_NAMES)}")
    if ppo_path is not None:
        models["ppo"] = ppo_path
    makers = _makers(models, seed, quick_mpc)
    return {n: makers[n]() for n in names if makers[n] is not None}
