"""``formation-env robotarium``: export a task and a policy as a Robotarium experiment.

Writes ``main.py`` (the rps API), ``portable.py`` (the reference controller in numpy),
``experiment.npz`` and ``README.txt`` into ``--out`` (see
:mod:`formation_env.baselines.robotarium`). ``--check`` then runs ``main.py`` in the rps
simulator, headless, and prints rps's violation counts and whether the formation formed.
"""

from __future__ import annotations

import argparse
import json
import sys

from formation_env.cli.commands._io import CommandError, add_output_arguments, resolve_out

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``robotarium`` with the CLI."""
    p = subparsers.add_parser(
        "robotarium",
        help="export a task and a policy as a Robotarium experiment (main.py on rps)",
        description="Write a Robotarium experiment (main.py on the rps API, the portable "
        "controller and its data) for a task under the Robotarium profile.",
    )
    p.add_argument("--task", required=True, help="registered task name or id, e.g. Star6-v2")
    p.add_argument(
        "--policy",
        default="reference",
        help="reference (default) or paper; ppo:/rllib: are refused",
    )
    p.add_argument("--n-robots", type=int, default=None, help="swarm size (default: the task's)")
    add_output_arguments(p, "the experiment (main.py, portable.py, experiment.npz)", docs=None)
    p.add_argument("--seed", type=int, default=0, help="seed of the start poses (default 0)")
    p.add_argument(
        "--check",
        action="store_true",
        help="run main.py in the rps simulator (headless) and report violations and formation",
    )
    p.set_defaults(func=run)


def _summary(task: str, n: int, policy: str, report: dict) -> str:
    first = report["first_formed_seconds"]
    formed = (
        f"formed after {first:.1f} s, held {report['formed_seconds']:.1f} s to the end"
        if report["formed_final"]
        else "not formed at the end"
    )
    return (
        f"robotarium check: {task}, {n} robots, {policy}: {report['iterations']} iterations "
        f"({report['seconds']:.1f} s); collisions {report['collisions']}, boundary "
        f"{report['boundary']}, actuator {report['actuator']}; {formed}; success "
        f"{'yes' if report['success'] else 'no'}; closest pair {report['min_pair_distance']:.3f} m"
    )


def run(args: argparse.Namespace) -> int:
    """Export (and optionally check) the experiment; exit 0, or 1 if the check fails."""
    from formation_env._atomic import atomic_path
    from formation_env.baselines.robotarium import (
        EXPERIMENT_FILES,
        check_experiment,
        export_experiment,
        require_rps,
    )

    if args.n_robots is not None and args.n_robots < 1:
        raise CommandError(f"--n-robots must be an integer >= 1, got {args.n_robots}")
    if args.seed < 0:
        raise CommandError(f"--seed must be >= 0, got {args.seed}")
    if args.check:
        require_rps()  # before anything is written
    out, _ = resolve_out("robotarium", args, [*EXPERIMENT_FILES, "check.json"], None)
    folder, config = export_experiment(args.task, args.policy, args.n_robots, out, seed=args.seed)
    print(f"formation-env robotarium: wrote {folder}/main.py ({config.n_robots} robots, "
          f"{config.max_cycles} iterations)", file=sys.stderr)  # fmt: skip
    if not args.check:
        return 0
    try:
        report = check_experiment(folder, config)
    except RuntimeError as exc:
        raise CommandError(str(exc)) from None
    with atomic_path(folder / "check.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    print(_summary(args.task, config.n_robots, args.policy, report))
    clean = report["collisions"] == report["boundary"] == report["actuator"] == 0
    return 0 if clean and report["formed_final"] else 1
