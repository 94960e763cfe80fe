"""``formation-env shapes``: draw the library shapes (EFD curve and IP zero set), as in
the paper's Figs. 1-2, and print each shape's numerical health."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

import numpy as np

from formation_env.cli.commands._io import ResultSet, add_output_arguments, resolve_out

__all__ = ["add_parser", "run", "draw_shapes"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``shapes`` subcommand."""
    p = subparsers.add_parser("shapes", help="draw the shape library (EFD and IP) and report")
    add_output_arguments(p, "shapes.png")
    p.add_argument(
        "--shape",
        action="append",
        default=None,
        help="library name or contour file (repeatable; default: the whole library)",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def draw_shapes(names: list[str] | list[Any], out_dir: str) -> list[dict]:
    """Draw each shape and its IP zero set; returns one report row per shape.

    Args:
        names: library names or contour files, or loaded shapes.
        out_dir: folder of ``shapes.png``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from formation_env._progress import progress_bar
    from formation_env.shapes import load_shape

    os.makedirs(out_dir, exist_ok=True)
    shapes = [load_shape(n) if isinstance(n, str) else n for n in names]
    cols = min(4, len(shapes))
    rows = int(np.ceil(len(shapes) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    report = []
    bar = progress_bar(shapes, desc="shapes", unit="shape")
    for ax, shape in zip(axes.ravel(), bar, strict=False):
        half = 1.6 * shape.size
        xs = np.linspace(-half, half, 400) + shape.center[0]
        ys = np.linspace(-half, half, 400) + shape.center[1]
        gx, gy = np.meshgrid(xs, ys)
        f = shape.ip(np.stack([gx, gy], axis=-1))
        ax.contourf(gx, gy, np.sign(f), levels=[-2, 0, 2], colors=["#dbe9f6", "white"])
        ax.contour(gx, gy, f, levels=[0.0], colors="tab:red", linestyles="dotted", linewidths=2.0)
        curve = shape.sample(600)
        ax.plot(*np.vstack([curve, curve[:1]]).T, color="black", lw=1.0)
        ax.set_title(f"{shape.name}: n={shape.n_harmonics}, deg {shape.degree}", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        d = shape.diagnostics(grid=121)
        report.append(
            {
                k: d[k]
                for k in (
                    "name",
                    "n_harmonics",
                    "degree",
                    "residual_max",
                    "grad_min_over_mean",
                    "n_traps",
                    "extra_zero_set",
                    "sign_errors",
                )
            }
        )
    for ax in axes.ravel()[len(shapes) :]:
        ax.axis("off")
    fig.suptitle("EFD curve (solid) and implicit polynomial zero set (dotted); F < 0 shaded")
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "shapes.png"), dpi=110)
    plt.close(fig)
    return report


def run(args: argparse.Namespace) -> int:
    """Draw the shapes and print their health; 0 on success, 2 on bad input."""
    from formation_env.shapes import list_shapes, load_shape

    out, _ = resolve_out("shapes", args, ["shapes.png"])
    shapes = [load_shape(n) for n in (args.shape or list_shapes())]  # bad input fails now
    with ResultSet(out) as results:
        report = draw_shapes(shapes, str(results.stage))
        results.path("shapes.png")
        figure = results.commit()[0]
    if args.json:
        print(json.dumps(report, indent=2))
        print(f"figure: {figure}", file=sys.stderr)
        return 0
    header = f"{'shape':18s} {'n':>2s} {'deg':>3s} {'max|F|/|∇F|':>12s} {'min|∇F|':>9s} "
    header += f"{'traps':>5s} {'extra zeros':>11s} {'sign errs':>9s}"
    print(header)
    print("-" * len(header))
    for r in report:
        print(
            f"{r['name']:18s} {r['n_harmonics']:2d} {r['degree']:3d} "
            f"{r['residual_max']:12.1e} {r['grad_min_over_mean']:9.1e} {r['n_traps']:5d} "
            f"{str(r['extra_zero_set']):>11s} {r['sign_errors']:9d}"
        )
    print(f"figure: {figure}")
    return 0
