"""``vibrobot config-path NAME``: the absolute path of a shipped config.

``NAME`` is ``<folder>/<stem>`` of a file in ``configs/`` (``ppo/vibrobot``, ``sac/vibrobot``,
``env/domain_randomized``, ``benchmark/full``, ``sweep/study``, ...), so that tools that take a
file path work from any directory::

    python -m rl_zoo3.train --algo ppo ... -conf "$(vibrobot config-path ppo/vibrobot)"

An unknown name is an input error (exit status 2) listing the known ones.
"""

from __future__ import annotations

import argparse

from vibrobot_env.files import shipped_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config-path", help="print the path of a shipped config (e.g. ppo/vibrobot)")
    p.add_argument("name", help="<folder>/<name> of a file in configs/, e.g. ppo/vibrobot, env/default")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print(shipped_config(args.name).resolve())
    return 0
