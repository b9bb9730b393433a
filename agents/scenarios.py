"""Former home of the scenarios; now :mod:`agents.evaluation.scenarios`."""

from agents.evaluation.scenarios import *  # noqa: F403
from agents.evaluation.scenarios import __all__  # noqa: F401
