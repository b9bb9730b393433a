"""Former home of the controllers; their names now live in :mod:`agents.controllers`."""

from agents.controllers import *  # noqa: F403
from agents.controllers import __all__  # noqa: F401
