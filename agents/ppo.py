"""Former home of PPO; its names now live in :mod:`agents.rl`."""

from agents.rl import *  # noqa: F403
from agents.rl import __all__  # noqa: F401
