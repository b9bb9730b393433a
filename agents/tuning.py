"""Former home of the gain tuning, now :mod:`agents.controllers.tuning`; ``python -m
agents.tuning`` still runs it."""

from agents.controllers.tuning import *  # noqa: F403
from agents.controllers.tuning import __all__, main  # noqa: F401

if __name__ == "__main__":
    raise SystemExit(main())
