"""Former home of the Ray Tune sweep; now :mod:`agents.distributed.sweep`."""

from agents.distributed.sweep import *  # noqa: F403
from agents.distributed.sweep import __all__  # noqa: F401
