"""The ``vibrobot`` command line: one subcommand per module of this package.

Each subcommand module defines ``add_parser(subparsers)`` (which sets ``func``) so that the
top-level parser stays small; heavy imports (torch, matplotlib) happen inside ``func``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS = ("demo", "reproduce", "bench", "train", "benchmark", "sweep", "map")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vibrobot",
        description="Exact physics, averaged theory, Gymnasium env and controllers for the "
        "two-body vibration-driven robot.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"vibrobot_cli.{name}")
        except ModuleNotFoundError as err:
            if err.name == f"vibrobot_cli.{name}":
                continue  # subcommand not shipped in this build
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as err:
        print(f"vibrobot {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vibrobot {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
