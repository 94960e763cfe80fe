"""``formation-env bench``: environment throughput beside MPE2 and VMAS, or against a revision.

The measurement lives in ``benchmarks/bench_envs.py`` (one implementation, also runnable
as ``python -m benchmarks.bench_envs``); this command is a thin front end for it, so it
needs a source checkout (the ``benchmarks`` folder is not part of the wheel).

``--compare REV`` runs ``benchmarks/bench_compare.py`` instead: this tree against another
git revision, alternating in fresh processes, reported as ratios (see that module).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from formation_env.cli.commands._io import CommandError, check_writable

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bench`` with the CLI."""
    p = subparsers.add_parser(
        "bench", help="benchmark the envs against MPE2 / VMAS in the same run"
    )
    p.add_argument("--quick", action="store_true", help="a short run (fewer rounds and steps)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument(
        "--plot",
        default=None,
        help="write the log-log scaling plot here (e.g. docs/figures/scaling.png)",
    )
    g = p.add_argument_group("regression check against another git revision")
    g.add_argument(
        "--compare",
        default=None,
        metavar="REV",
        help="time this tree against git revision REV (a commit, tag, branch, HEAD~5), "
        "alternating in fresh processes; prints ratios ours/theirs",
    )
    g.add_argument(
        "--rounds",
        type=int,
        default=None,
        metavar="K",
        help="with --compare: rounds of fresh processes (default 7, 3 with --quick)",
    )
    g.add_argument(
        "--out",
        default=None,
        metavar="FILE",
        help="with --compare: also write the JSON results to FILE (complete or untouched)",
    )
    g.add_argument(
        "--threads",
        type=int,
        default=1,
        help="with --compare: numba threads of the benchmark processes (default 1)",
    )
    # test-only knobs of --compare (see benchmarks/bench_compare.py)
    g.add_argument("--tree", default=None, help=argparse.SUPPRESS)
    g.add_argument("--cases", default=None, help=argparse.SUPPRESS)
    g.add_argument("--steps-scale", type=float, default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def _check_flags(args: argparse.Namespace) -> None:
    """Refuse flags that belong to the other mode, before anything runs.

    Why: ``--rounds 9`` without ``--compare`` would be ignored quietly, and ``--plot``
    with it would never be written.

    Raises:
        CommandError: a flag of ``--compare`` without it, or ``--plot`` with it.
    """
    if args.compare is None:
        for flag, value in (("--rounds", args.rounds), ("--out", args.out)):
            if value is not None:
                raise CommandError(f"{flag} belongs to --compare REV: add it, or drop {flag}")
    elif args.plot is not None:
        raise CommandError("--plot belongs to the full benchmark, not to --compare: drop it")


def _check_plot(plot: str) -> None:
    """Refuse a ``--plot`` file that cannot be written, before the benchmark runs.

    Why: the plot is written last, after a run of 15 s or more; an unwritable folder, a
    folder given as the file or a format matplotlib cannot write would only fail then.

    Raises:
        CommandError: no extension or one matplotlib does not write, the path is a
            folder, or its folder cannot be created or written.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    path = Path(plot)
    if path.is_dir():
        raise CommandError(f"--plot {plot!r} is a folder: give a file name such as scaling.png")
    formats = FigureCanvasBase.get_supported_filetypes()
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in formats:
        raise CommandError(
            f"--plot {plot!r} needs the extension of an image format: "
            f"{', '.join('.' + f for f in sorted(formats))}"
        )
    check_writable(path.parent, option="--plot")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark; 2 if the ``benchmarks`` package cannot be imported."""
    import os

    _check_flags(args)
    if args.plot is not None:
        _check_plot(args.plot)

    # the console script's sys.path holds neither the working directory nor the source
    # tree: look for benchmarks/ in both (an editable install or a run from the root)
    here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    for root in (os.getcwd(), here):
        if os.path.isdir(os.path.join(root, "benchmarks")) and root not in sys.path:
            sys.path.insert(0, root)
    try:
        if args.compare is not None:
            from benchmarks.bench_compare import run_from_args as run_compare
        else:
            from benchmarks.bench_envs import run_from_args
    except ImportError:
        print(
            "formation-env bench needs a source checkout: run it from the repository root "
            "(the benchmarks/ folder is not installed)",
            file=sys.stderr,
        )
        return 2
    if args.compare is not None:
        # a bad revision or no git checkout: CompareError, a ValueError, which the CLI's
        # guard reports as one line with exit code 2
        return run_compare(args, args.compare)
    return run_from_args(args)
