"""``formation-env train``: the PPO recipe of :mod:`formation_env.training.ppo` from the
command line.

Every field of :class:`formation_env.training.ppo.Args` is a flag (``--num-swarms``,
``--w-spring`` ...), with the field's docstring as help; ``--timesteps`` is short for
``--total-timesteps``.
stable-baselines3 is imported only when the command runs, so ``formation-env --help``
works without the training extras.

The flags come from the dataclass through :mod:`formation_env.training.flags` (the
recipe owns its flags; why argparse rather than tyro is said there).

Example::

    formation-env train --task ellipse5 --timesteps 3000000 --seed 0 --out runs/
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_parser", "add_arguments", "args_from_namespace", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one flag per :class:`formation_env.training.ppo.Args` field to ``parser``."""
    from formation_env.training.flags import add_arguments as add_dataclass_arguments
    from formation_env.training.ppo import Args

    add_dataclass_arguments(parser, Args, aliases={"total_timesteps": ("--timesteps",)})


def args_from_namespace(ns: argparse.Namespace) -> Any:
    """Build :class:`formation_env.training.ppo.Args` from parsed flags."""
    from formation_env.training.flags import from_namespace
    from formation_env.training.ppo import Args

    return from_namespace(ns, Args)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``train`` on the CLI's subparsers."""
    parser = subparsers.add_parser(
        "train",
        help="train a shared PPO policy (stable-baselines3)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    try:
        add_arguments(parser)
    except ImportError:  # training extras missing: keep the CLI usable
        parser.add_argument("rest", nargs=argparse.REMAINDER)
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """Train, print where the checkpoints went and the wall time."""
    from formation_env.cli.commands._io import TRAIN_HINT, check_writable, preflight_policies

    try:
        from formation_env.training.ppo import train, validate_args
    except ImportError as exc:  # the training extras are not installed
        raise ImportError(
            f"formation-env train needs the training extra: {TRAIN_HINT} ({exc})"
        ) from exc
    train_args = args_from_namespace(args)
    validate_args(train_args)  # before the run folder exists
    check_writable(train_args.out)
    if train_args.resume:
        preflight_policies([f"ppo:{train_args.resume}"], "formation-env train")
    res = train(train_args)
    print(f"run directory: {res.run_dir}")
    print(f"final checkpoint: {res.final_path}")
    if res.best_path is not None:
        print(f"best checkpoint (held-out seeds): {res.best_path}")
    print(f"robot-steps: {res.num_timesteps}, training wall time: {res.wall_s:.1f} s")
    if res.history:
        last = res.history[-1]
        print(
            f"last evaluation: success {last['success_rate']:.2f}, "
            f"final distance {last['final_mean_distance']:.4f}, "
            f"spring error {last['spring_error']:.4f}"
        )
    return 0
