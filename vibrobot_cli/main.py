"""The ``vibrobot`` command line: one subcommand per module of this package.

Each subcommand module defines ``add_parser(subparsers)`` (which sets ``func``) so that the
top-level parser stays small; heavy imports (torch, matplotlib) happen inside ``func``.

Exit statuses, the same for every subcommand (:data:`EXIT_STATUSES`): 0 success; 1 some
sweep trials or map tasks failed (the others' results are written), or an unexpected error
(with its traceback: any exception other than the input errors below is a bug); 2 a usage or
input error (bad arguments, a malformed or invalid file, an unusable output folder: argparse's
errors and :class:`vibrobot_env.errors.UserInputError`), reported in one line before any long
computation (and before Ray starts); 130 interrupted (Ctrl-C, or SIGTERM during ``vibrobot
train``), after saving what can be resumed.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import textwrap
import traceback

from vibrobot_env.errors import UserInputError

SUBCOMMANDS = ("demo", "reproduce", "bench", "train", "benchmark", "sweep", "study", "map", "config_path")

#: The exit statuses of every ``vibrobot`` command.
EXIT_STATUSES = {
    0: "success",
    1: "some sweep trials or map tasks failed (the others' results are written), or an "
    "unexpected error (with its traceback)",
    2: "usage or input error (bad arguments, a malformed or invalid file, an unusable output "
    "folder), reported before any long computation",
    130: "interrupted (Ctrl-C; SIGTERM during train), after saving what can be resumed",
}


def exit_status_help() -> str:
    """The exit-status table of ``vibrobot --help``."""
    lines = ["exit status (every command):"]
    for code, text in EXIT_STATUSES.items():
        wrapped = textwrap.wrap(text, 70)
        lines.append(f"  {code:<4} {wrapped[0]}")
        lines += [f"       {more}" for more in wrapped[1:]]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vibrobot",
        description="Exact physics, averaged theory, Gymnasium env and controllers for the "
        "two-body vibration-driven robot.",
        epilog=exit_status_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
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
    """Run one ``vibrobot`` command; returns its exit status (:data:`EXIT_STATUSES`).

    A :class:`~vibrobot_env.errors.UserInputError` (the user's input is unusable) is shown as
    one line, status 2; any other exception is a bug and is shown with its traceback, status 1
    (a plain ``ValueError`` too: it does not say that the user's input was at fault)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserInputError as err:
        print(f"vibrobot {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vibrobot {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception:
        traceback.print_exc()
        print(
            f"vibrobot {args.command}: internal error (the traceback above); please report it",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
