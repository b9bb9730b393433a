"""Argument types shared by the subcommands (argparse reports a bad value as a usage error
naming the option, exit status 2, before the command does anything)."""

from __future__ import annotations

import argparse
import math

__all__ = ["positive_int"]


def positive_int(text: str) -> int:
    """An integer >= 1, also written as a float with an integer value (``1e6``, ``2000.0``:
    the sweep files write budgets so); ``inf``, ``nan``, ``1.5``, ``0`` are refused.  E.g.
    ``--num-cpus`` (with 0 CPUs a local Ray instance runs nothing and the command would wait
    forever) and ``--timesteps``.  argparse names the option in its error."""
    try:
        value = int(text)
    except ValueError:
        try:
            number = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
        if not math.isfinite(number) or not number.is_integer():
            raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
        value = int(number)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value
