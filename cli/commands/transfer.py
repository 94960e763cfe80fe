"""``formation-env transfer``: the transfer protocol, any policy across swarm sizes.

Each cell is the registered task with ``n_robots = N`` (its episode length re-derived by
the task's length model), played on the same seeds by every policy, the reference always
among them (:mod:`formation_env.baselines.transfer`). It writes ``transfer.json`` (every
row and the command's settings), ``transfer.md`` (the table) and ``transfer.png``
(success, spacing error and time to formation against N).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from formation_env.cli.commands._io import (
    CommandError,
    ResultSet,
    add_output_arguments,
    preflight_policies,
    require_positive,
    resolve_out,
)

__all__ = ["add_parser", "run"]

#: the sizes of the protocol (the issue of a published transfer claim: 3 to 96)
DEFAULT_SIZES: tuple[int, ...] = (3, 6, 12, 24, 48, 96)
_MARKER = "transfer.json"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``transfer`` subcommand."""
    p = subparsers.add_parser(
        "transfer",
        help="play policies across swarm sizes on the same seeds, beside the reference",
        description="The transfer protocol: every policy on the task at each swarm size N, "
        "on the same episode seeds S, S+1, ..., the reference always included. Writes a "
        "table and a plot of success, spacing error and time to formation against N.",
    )
    p.add_argument(
        "--policy",
        action="append",
        metavar="SPEC",
        help="reference, paper, random, zero, ppo:PATH or rllib:PATH; repeatable or "
        "comma-separated (the reference is always added)",
    )
    p.add_argument("--task", default="Star6-v2", metavar="ID", help="task id (default Star6-v2)")
    p.add_argument(
        "--sizes",
        nargs="+",
        default=None,
        metavar="N",
        help=f"swarm sizes (default: {' '.join(map(str, DEFAULT_SIZES))})",
    )
    p.add_argument("--episodes", type=int, default=20, help="episodes per cell (default 20)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed S (default 0)")
    p.add_argument(
        "--safety-filter", choices=("barrier",), help="every cell with the barrier safety filter"
    )
    p.add_argument("--json", action="store_true", help="print the rows as JSON to stdout")
    add_output_arguments(p, "transfer.json, transfer.md and transfer.png", docs=None)
    p.set_defaults(func=run)


def _plan(args: argparse.Namespace) -> tuple[dict[str, str], list[int], dict[str, Any]]:
    """The policies (label -> spec), the sizes and the env changes; bad input refused."""
    from formation_env.baselines.specs import policy_factory, policy_label, split_policy_specs
    from formation_env.baselines.transfer import check_sizes
    from formation_env.task.registry import get_task

    require_positive("--episodes", args.episodes)
    if args.seed < 0:
        raise CommandError(f"--seed must be >= 0, got {args.seed}")
    sizes = check_sizes(DEFAULT_SIZES if args.sizes is None else args.sizes)
    get_task(args.task)  # an unknown id fails now, listing the known ones
    try:
        specs = split_policy_specs(args.policy) if args.policy else []
    except ValueError as exc:
        raise CommandError(f"--policy: {exc}") from None
    specs = ["reference"] + [s for s in specs if s != "reference"]
    for s in specs:
        policy_factory(s)  # unknown names fail now
    preflight_policies(specs, "formation-env transfer")
    labels = [policy_label(s) for s in specs]
    if len(set(labels)) != len(labels):
        raise CommandError(f"--policy gives two policies the same label: {labels}")
    changes = {"safety_filter": args.safety_filter} if args.safety_filter else {}
    return dict(zip(labels, specs)), sizes, changes


def run(args: argparse.Namespace) -> int:
    """Run the protocol; 0 on success, 2 on bad options (one line on stderr)."""
    policies, sizes, changes = _plan(args)
    out, _ = resolve_out("transfer", args, [_MARKER])
    from formation_env._progress import progress_bar
    from formation_env.baselines.transfer import (
        plot_transfer,
        run_transfer,
        transfer_rows,
        transfer_table,
    )

    t0 = time.perf_counter()
    seeds = list(range(args.seed, args.seed + args.episodes))
    bar = progress_bar(total=len(policies) * len(sizes), desc="transfer", unit="cell")
    done = [0]

    def step(label: str, n: int) -> None:
        if done[0]:
            bar.update(1)
        done[0] += 1
        bar.set_postfix_str(f"{label} N={n}", refresh=True)

    results = run_transfer(policies, args.task, sizes, seeds, changes, progress=step)
    bar.update(1)
    bar.close()
    rows = transfer_rows(results)
    doc = {
        "task": args.task,
        "sizes": sizes,
        "seeds": seeds,
        "policies": policies,
        "env_changes": changes,
        "rows": rows,
        "wall_s": round(time.perf_counter() - t0, 2),
    }
    with ResultSet(out) as rs:
        with open(rs.path(_MARKER), "w") as fh:
            json.dump(doc, fh, indent=1)
        with open(rs.path("transfer.md"), "w") as fh:
            fh.write(transfer_table(rows, markdown=True))
        plot_transfer(rows, args.task, rs.path("transfer.png"))
        written = rs.commit()
    log = sys.stderr if args.json else sys.stdout
    if args.json:
        print(json.dumps(rows, indent=1))
    print(transfer_table(rows), file=log)
    print(f"wrote: {', '.join(written)}", file=log)
    print(f"wall time: {doc['wall_s']:.1f} s", file=log)
    return 0
