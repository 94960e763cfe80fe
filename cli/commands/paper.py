"""``formation-env paper``: reproduce the six simulations of the paper's section 5."""

from __future__ import annotations

import argparse
import json
import sys

from formation_env.cli.commands._io import (
    CommandError,
    ResultSet,
    add_output_arguments,
    resolve_out,
)

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``paper`` subcommand."""
    p = subparsers.add_parser(
        "paper",
        help="run the six simulations of section 5 (figures + results table)",
        description=(
            "Run the paper's six simulations (Figs. 5-10), write trajectory figures with "
            "snapshots and a results table (markdown and JSON), and check the acceptance "
            "bars. Exit status 1 if a scenario fails."
        ),
    )
    add_output_arguments(p, "paper_*.png and paper_results.{md,json}")
    p.add_argument("--json", action="store_true", help="print the records as JSON to stdout")
    p.add_argument("--law", choices=("paper", "robust"), default="paper", help="phase-1 law")
    p.add_argument(
        "--printed",
        action="store_true",
        help="use the law exactly as printed (plus errata) instead of our corrected defaults",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument(
        "--seeds",
        type=int,
        default=0,
        metavar="N",
        help="instead: run every group scenario from N seeded start clusters and print the "
        "pass counts and worst values",
    )
    p.add_argument(
        "--ablation",
        action="store_true",
        help="with --seeds: sweep every configuration of the closing note (docs/paper.md)",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the reproduction; print a table (or JSON); 0 if every scenario passed."""
    from formation_env.baselines.paper import results_markdown, run_paper
    from formation_env.control import ControllerParams

    if args.seeds < 0:
        raise CommandError(f"--seeds must be >= 0, got {args.seeds}")
    if args.ablation and args.seeds == 0:
        raise CommandError("--ablation sweeps seeds: give --seeds N (N >= 1) with it")
    params = ControllerParams.printed() if args.printed else ControllerParams()
    params = params.replace(phase1_law=args.law)
    if args.seeds > 0:
        if args.out is not None or args.docs:
            raise CommandError("--seeds prints a table and writes no files: drop --out/--docs")
        return _sweep(args, params)
    out, _ = resolve_out("paper", args, ["paper_results.json"])
    with ResultSet(out) as results:
        records = run_paper(
            str(results.stage), params, figures=not args.no_figures, progress=not args.json
        )
        results.adopt_folder()
        results.commit()
    if args.json:
        json.dump(records, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(results_markdown(records))
        print(f"figures and tables written to {out}")
    return 0 if all(r["passed"] for r in records) else 1


def _sweep(args: argparse.Namespace, params: object) -> int:
    from formation_env.baselines.paper import ABLATIONS, _json_safe, seed_sweep, sweep_markdown

    configs = dict(ABLATIONS) if args.ablation else {"this configuration": params}
    sweeps = {}
    for name, p in configs.items():
        if not args.json:
            print(f"sweeping: {name}", file=sys.stderr)
        sweeps[name] = seed_sweep(p, args.seeds, progress=not args.json)
    if args.json:
        json.dump(_json_safe(sweeps), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(sweep_markdown(sweeps))
    return 0
