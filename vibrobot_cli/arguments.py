"""Argument types shared by the subcommands (argparse reports a bad value as a usage error
naming the option, exit status 2, before the command does anything)."""

from __future__ import annotations

import argparse
import math

__all__ = ["non_negative_int", "positive_int"]


def _integer(text: str, minimum: int) -> int:
    """An integer >= ``minimum``, also written as a float with an integer value (``1e6``,
    ``2000.0``); ``ArgumentTypeError`` for anything else (``inf``, ``nan``, ``1.5``)."""
    expected = f"expected an integer >= {minimum}, got {text!r}"
    try:
        value = int(text)
    except ValueError:
        try:
            number = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(expected) from None
        if not math.isfinite(number) or not number.is_integer():
            raise argparse.ArgumentTypeError(expected) from None
        value = int(number)
    if value < minimum:
        raise argparse.ArgumentTypeError(expected)
    return value


def positive_int(text: str) -> int:
    """An integer >= 1, also written as a float with an integer value (``1e6``, ``2000.0``:
    the sweep files write budgets so); ``inf``, ``nan``, ``1.5``, ``0`` are refused.  E.g.
    ``--num-cpus`` (with 0 CPUs a local Ray instance runs nothing and the command would wait
    forever) and ``--timesteps``.  argparse names the option in its error."""
    return _integer(text, 1)


def non_negative_int(text: str) -> int:
    """An integer >= 0 (as :func:`positive_int`, 0 allowed): e.g. a frequency where 0 means
    off (``--checkpoint-freq 0``)."""
    return _integer(text, 0)
