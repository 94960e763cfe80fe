"""The ``formation-env`` command line.

Each subcommand lives in its own module under :mod:`formation_env.commands` and exposes
``add_parser(subparsers)`` and ``run(args) -> int``. The modules import their heavy
dependencies (matplotlib, torch, stable-baselines3) inside ``run``, so building the parser
stays fast and an optional extra that is not installed only affects its own command.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

__all__ = ["main", "SUBCOMMANDS"]

#: subcommand name -> module under ``formation_env.commands``
SUBCOMMANDS: dict[str, str] = {
    "shapes": "shapes",
    "paper": "paper",
    "basin": "basin",
    "render": "render",
    "evaluate": "evaluate",
    "train": "train",
    "bench": "bench",
}


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="formation-env",
        description="Shape formation by swarms of nonholonomic robots (Esin & Unel).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name in SUBCOMMANDS.values():
        module = importlib.import_module(f"formation_env.commands.{module_name}")
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``formation-env`` console script."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
