"""``formation-env basin``: basin of attraction of the phase-1 law for one shape."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``basin`` subcommand."""
    p = subparsers.add_parser(
        "basin",
        help="fraction of random starts from which a robot reaches the curve",
        description=(
            "Sample uniformly random starts in the arena (center ± 3 x shape.size), run "
            "one point robot from each with the chosen phase-1 law, and report the "
            "fraction that comes within 0.02 of the curve within 20 s; draw a map of "
            "where the failures start."
        ),
    )
    p.add_argument(
        "--shape",
        required=True,
        help="library shape name, 'random' (a random 7-harmonic contour from --seed) or a "
        "contour file",
    )
    p.add_argument("--law", choices=("paper", "robust"), default="paper", help="phase-1 law")
    p.add_argument("--starts", type=int, default=2000, help="number of random starts")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts (and random shape)")
    p.add_argument("--t-max", type=float, default=20.0, help="time budget in seconds")
    p.add_argument("--tol", type=float, default=0.02, help="success distance to the curve")
    p.add_argument("--out", default=os.path.join("docs", "figures"), help="folder of the map")
    p.add_argument("--no-figure", action="store_true", help="skip the map")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)
    return p


def _load(name: str, seed: int) -> Any:
    import numpy as np

    from formation_env import shapes

    if name == "random":
        return shapes.random_shape(np.random.default_rng(seed), n_harmonics=7)
    loader = getattr(shapes, "load_shape", None)
    if loader is not None:
        return loader(name)
    if os.path.isfile(name):
        return shapes.Shape.from_file(name)
    return shapes.get_shape(name)


def run(args: argparse.Namespace) -> int:
    """Run the study; print a line (or JSON); 0 on success, 2 on bad input."""
    import numpy as np

    from formation_env.basin import basin_study, plot_basin

    if args.starts < 1:
        raise ValueError(f"--starts must be >= 1, got {args.starts}")
    shape = _load(args.shape, args.seed)
    rng = np.random.default_rng(args.seed)
    result = basin_study(
        shape,
        args.law,
        args.starts,
        rng,
        t_max=args.t_max,
        tol=args.tol,
        progress=not args.json,
        seed=args.seed,
    )
    summary = result.summary()
    if args.shape == "random" or os.path.isfile(args.shape):
        summary["shape"] = args.shape if args.shape == "random" else os.path.basename(args.shape)
    if not args.no_figure:
        tag = str(summary["shape"]).replace(os.sep, "_").replace(".", "_")
        path = os.path.join(args.out, f"basin_{tag}_{args.law}.png")
        plot_basin(result, shape, path)
        summary["figure"] = path
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(
            f"{summary['shape']:>18s}  law={args.law:6s}  starts={summary['starts']}  "
            f"success={100 * summary['success_rate']:.2f} %  failed={summary['n_failed']}  "
            f"median t={summary['median_reach_time']}"
        )
        if "figure" in summary:
            print(f"map: {summary['figure']}")
    return 0
