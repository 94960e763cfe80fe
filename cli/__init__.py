"""The ``formation-env`` command line.

Each subcommand lives in its own module under :mod:`formation_env.cli.commands` and exposes
``add_parser(subparsers)`` and ``run(args) -> int``. The modules import their heavy
dependencies (matplotlib, torch, stable-baselines3) inside ``run``, so building the parser
stays fast and an optional extra that is not installed only affects its own command.

Every subcommand fails the same way (:mod:`formation_env.cli.commands._io`): bad input is one
line on stderr and exit code 2, Ctrl-C one line and exit code 130.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from formation_env.cli.commands._io import OneLineArgumentParser, run_guarded

__all__ = ["main", "SUBCOMMANDS"]

#: subcommand name -> module under ``formation_env.cli.commands``
SUBCOMMANDS: dict[str, str] = {
    "shapes": "shapes",
    "paper": "paper",
    "basin": "basin",
    "render": "render",
    "evaluate": "evaluate",
    "train": "train",
    "bench": "bench",
    "warmup": "warmup",
    "robotarium": "robotarium",
    "transfer": "transfer",
}


def _version() -> str:
    import formation_env

    return str(formation_env.__version__)


def _build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(
        prog="formation-env",
        description="Shape formation by swarms of nonholonomic robots (Esin & Unel).",
    )
    parser.add_argument("--version", action="version", version=f"formation-env {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name in SUBCOMMANDS.values():
        module = importlib.import_module(f"formation_env.cli.commands.{module_name}")
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``formation-env`` console script (and ``python -m formation_env``)."""
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0) or a usage error (2, one line)
        return exc.code if isinstance(exc.code, int) else 2
    return run_guarded(args.func, args, prog=f"formation-env {args.command}")


if __name__ == "__main__":
    sys.exit(main())
