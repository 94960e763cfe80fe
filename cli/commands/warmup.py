"""``formation-env warmup``: compile the kernels once, ahead of the first real run.

With a cold numba cache the first env step compiles the fused kernel (about 20-30 s on a
2-core machine). The README's main command runs this first, so that the user is told
what is happening and every later run starts in about a second. A second call loads the
cached machine code and returns at once.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``warmup`` with the CLI."""
    p = subparsers.add_parser(
        "warmup", help="compile the simulator's kernels once (first run only)"
    )
    p.add_argument(
        "--parallel",
        action="store_true",
        help="also the multi-threaded step of batches of 2,048 robots and more (~20 s more)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compile or load every kernel; prints how long it took."""
    import formation_env

    print("formation-env warmup: compiling kernels (first run only, about 75 s on 2 cores) ...",
          file=sys.stderr, flush=True)  # fmt: skip
    seconds = formation_env.warmup(parallel=bool(args.parallel), progress=True)
    print(f"formation-env warmup: kernels ready in {seconds:.1f} s", file=sys.stderr)
    return 0
