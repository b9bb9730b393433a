"""Argument types shared by the subcommands (argparse reports a bad value as a usage error,
exit status 2, before the command does anything)."""

from __future__ import annotations

import argparse

__all__ = ["positive_int"]


def positive_int(text: str) -> int:
    """An integer >= 1 (e.g. ``--num-cpus``: with 0 CPUs a local Ray instance runs nothing
    and the command would wait forever)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value
