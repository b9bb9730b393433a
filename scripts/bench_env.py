"""Env speed benchmark: ``python scripts/bench_env.py`` (same as ``vibrobot bench``)."""

import sys

from vibrobot_cli.main import main

raise SystemExit(main(["bench", *sys.argv[1:]]))
