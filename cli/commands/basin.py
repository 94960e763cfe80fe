"""``formation-env basin``: basin of attraction of the phase-1 law for one shape."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any

from formation_env.cli.commands._io import (
    CommandError,
    ResultSet,
    add_output_arguments,
    add_ray_arguments,
    require_memory,
    require_positive,
    resolve_out,
)

__all__ = ["add_parser", "run", "memory_estimate", "ray_size_note"]

#: bytes per start and per time step that the batched simulation records (poses 3,
#: references 2, commands 2 float64, and two boolean flags)
_BYTES_PER_START_STEP = (3 + 2 + 2) * 8 + 2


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
    add_output_arguments(p, "the map basin_SHAPE_LAW.png")
    p.add_argument("--no-figure", action="store_true", help="skip the map")
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: one batched simulation; ray: the starts split over Ray tasks (same "
        "result; needs the rllib extra)",
    )
    add_ray_arguments(p)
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


def _tag(name: str, shape: Any) -> str:
    """The shape's part of the map's file name (as in ``basin_spiky_star_paper.png``)."""
    if name == "random":
        label = name
    elif os.path.isfile(name):
        label = os.path.basename(name)
    else:
        label = str(getattr(shape, "name", name))
    return label.replace(os.sep, "_").replace(".", "_")


def memory_estimate(starts: int, t_max: float, dt: float) -> int:
    """Bytes the study records for ``starts`` robots over ``t_max`` seconds (upper bound)."""
    steps = int(round(t_max / dt)) + 1
    return steps * int(starts) * _BYTES_PER_START_STEP


def _validate(args: argparse.Namespace) -> None:
    """Refuse bad numbers before any work, naming the option and the value."""
    from formation_env.dynamics import DEFAULT_DT

    require_positive("--starts", args.starts, integer=True)
    require_positive("--t-max", args.t_max)
    require_positive("--tol", args.tol)
    if args.seed < 0:
        raise CommandError(f"--seed must be >= 0, got {args.seed}")
    require_memory(
        memory_estimate(args.starts, args.t_max, DEFAULT_DT),
        f"--starts {args.starts} over --t-max {args.t_max:g} s "
        f"({math.ceil(args.t_max / DEFAULT_DT)} steps x {args.starts} starts x "
        f"{_BYTES_PER_START_STEP} B)",
        "use fewer starts or a shorter --t-max",
    )
    backend = getattr(args, "backend", "local")
    workers, address = getattr(args, "workers", None), getattr(args, "address", None)
    if backend != "ray":
        if workers is not None or address is not None:
            raise CommandError("--workers and --address need --backend ray")
        return
    if workers is not None:
        require_positive("--workers", workers, integer=True)
    from formation_env.ray_backend import import_ray

    import_ray()  # missing extra: one line naming it, before any work


def ray_size_note(starts: int, t_max: float, joined: bool) -> str | None:
    """The note for a ``--backend ray`` study too small for Ray to pay (None: large enough).

    The work is start-steps: starts x the steps of ``t_max`` (the study may stop earlier,
    when every start has arrived; :mod:`formation_env.ray_breakeven` has the break-even).
    """
    from formation_env.dynamics import DEFAULT_DT
    from formation_env.ray_breakeven import ray_note

    steps = int(round(t_max / DEFAULT_DT))
    described = f"{starts:,} starts x {steps:,} steps"
    return ray_note("basin", starts * steps, described, joined=joined)


def run(args: argparse.Namespace) -> int:
    """Run the study; print a line (or JSON); 0 on success, 2 on bad input."""
    import numpy as np

    from formation_env.baselines.basin import basin_study, plot_basin

    _validate(args)
    shape = _load(args.shape, args.seed)
    out = None
    tag = _tag(args.shape, shape)
    if not args.no_figure:
        out, _ = resolve_out("basin", args, [f"basin_{tag}_{args.law}.png"])
    rng = np.random.default_rng(args.seed)
    options = {"t_max": args.t_max, "tol": args.tol, "seed": args.seed}
    if getattr(args, "backend", "local") == "ray":
        from formation_env.baselines.basin_ray import basin_study_ray

        note = ray_size_note(args.starts, args.t_max, joined=args.address is not None)
        if note:
            print(note, file=sys.stderr)

        result = basin_study_ray(
            shape, args.law, args.starts, rng, workers=args.workers, address=args.address, **options
        )
    else:
        result = basin_study(shape, args.law, args.starts, rng, progress=not args.json, **options)
    summary = result.summary()
    if args.shape == "random" or os.path.isfile(args.shape):
        summary["shape"] = args.shape if args.shape == "random" else os.path.basename(args.shape)
    if out is not None:
        name = f"basin_{tag}_{args.law}.png"
        with ResultSet(out) as results:
            plot_basin(result, shape, results.path(name))
            summary["figure"] = results.commit()[0]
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
