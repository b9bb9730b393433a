"""Compatibility alias of :mod:`vibrobot_env.paper` (the paper's section 4 reproduced).

The code moved to the package :mod:`vibrobot_env.paper`; this module re-exports the names it
had, so ``from vibrobot_env.reproduce import reproduce`` keeps working.  New code imports
from :mod:`vibrobot_env.paper`.
"""

from vibrobot_env.paper import (
    CASES,
    DEFAULT_N_PERIODS,
    DEFAULT_RTOL,
    DEFAULT_SAMPLES_PER_PERIOD,
    DEFAULT_WINDOW,
    FIGURES,
    PAPER,
    ROUNDED,
    SETTLE_RTOL,
    ExactRun,
    Reproduction,
    amplitude_printed_29,
    averaged_with_rotor_speed,
    measure_exact,
    reproduce,
    steady_onset,
    table_markdown,
    write_figures,
    write_outputs,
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
    "ExactRun",
    "Reproduction",
    "amplitude_printed_29",
    "averaged_with_rotor_speed",
    "measure_exact",
    "reproduce",
    "steady_onset",
    "table_markdown",
    "write_figures",
    "write_outputs",
]
