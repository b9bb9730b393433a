"""The paper, reproduced and compared: section 4 recomputed, and the exact map against the theory.

This package puts the paper's printed numbers next to this code's averaged theory
(:mod:`vibrobot_env.averaged`) and the exact ODE (6)-(8) (:mod:`vibrobot_env.dynamics`,
:mod:`vibrobot_env.exact_map`).  ``vibrobot reproduce`` runs :func:`reproduce` and
:func:`write_outputs`; ``scripts/plot_exact_map.py`` runs :func:`compare_with_averaged` and
:func:`plot_exact_vs_averaged`.  The write-up of the results is ``docs/paper_reproduction.md``.

Modules, each importing only the ones above it:

* :mod:`~vibrobot_env.paper.printed` -- the paper's printed numbers (:data:`PAPER`), cases and
  the printed (erratum) form of eq. (29);
* :mod:`~vibrobot_env.paper.exact_runs` -- the exact ODE from rest and its steady window
  (:func:`measure_exact`, :func:`steady_onset`);
* :mod:`~vibrobot_env.paper.comparison` -- exact vs averaged (:func:`compare_with_averaged`,
  :func:`averaged_with_rotor_speed`);
* :mod:`~vibrobot_env.paper.velocity_models` -- the paper's model, the corrected averaged model
  and the exact map side by side (:func:`compare_velocity_models`);
* :mod:`~vibrobot_env.paper.reproduction` -- every number of section 4 (:func:`reproduce`);
* :mod:`~vibrobot_env.paper.figures` -- Figs. 3-6, ``fig_velocity_models.png`` and
  :func:`plot_exact_vs_averaged`;
* :mod:`~vibrobot_env.paper.report` -- ``table.md``, ``velocity_models.md``, ``numbers.json``,
  Markdown tables.
"""

from vibrobot_env.paper.comparison import (
    averaged_steady_or_nan,
    averaged_with_rotor_speed,
    compare_with_averaged,
)
from vibrobot_env.paper.exact_runs import (
    DEFAULT_N_PERIODS,
    DEFAULT_RTOL,
    DEFAULT_SAMPLES_PER_PERIOD,
    DEFAULT_WINDOW,
    SETTLE_RTOL,
    ExactRun,
    measure_exact,
    steady_onset,
)
from vibrobot_env.paper.figures import FIGURES, VELOCITY_MODELS_FIGURE, plot_exact_vs_averaged, write_figures
from vibrobot_env.paper.printed import CASES, PAPER, ROUNDED, amplitude_printed_29
from vibrobot_env.paper.report import (
    comparison_markdown,
    table_markdown,
    velocity_models_markdown,
    write_outputs,
)
from vibrobot_env.paper.reproduction import Reproduction, reproduce
from vibrobot_env.paper.velocity_models import (
    TABLE_PHI0S,
    WORST_FROM,
    VelocityModels,
    compare_velocity_models,
)

__all__ = [
    "CASES",
    "DEFAULT_N_PERIODS",
    "DEFAULT_RTOL",
    "DEFAULT_SAMPLES_PER_PERIOD",
    "DEFAULT_WINDOW",
    "FIGURES",
    "PAPER",
    "ROUNDED",
    "SETTLE_RTOL",
    "TABLE_PHI0S",
    "VELOCITY_MODELS_FIGURE",
    "WORST_FROM",
    "ExactRun",
    "Reproduction",
    "VelocityModels",
    "amplitude_printed_29",
    "averaged_steady_or_nan",
    "averaged_with_rotor_speed",
    "compare_velocity_models",
    "compare_with_averaged",
    "comparison_markdown",
    "measure_exact",
    "plot_exact_vs_averaged",
    "reproduce",
    "steady_onset",
    "table_markdown",
    "velocity_models_markdown",
    "write_figures",
    "write_outputs",
]
