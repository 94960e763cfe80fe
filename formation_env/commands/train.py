"""``formation-env train``: the PPO recipe of :mod:`formation_env.training.ppo` from the
command line.

Every field of :class:`formation_env.training.ppo.Args` is a flag (``--num-swarms``,
``--w-spring`` ...), with the field's docstring as help; ``--timesteps`` is short for
``--total-timesteps``.
stable-baselines3 is imported only when the command runs, so ``formation-env --help``
works without the training extras.

The flags are built here from the dataclass (types, defaults, field docstrings) rather
than by tyro: the documented commands use ``--flag true/false`` and ``--net-arch 64 64``
and the ``--timesteps`` alias, which tyro spells differently (``--flag/--no-flag``), and
tyro builds its own parser rather than a subparser of ``formation-env``; the 60 lines
here cost no dependency.

Example::

    formation-env train --task ellipse5 --timesteps 3000000 --seed 0 --out runs/
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any

__all__ = ["add_parser", "add_arguments", "args_from_namespace", "run"]


def _bool(text: str) -> bool:
    low = text.strip().lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def _optional(conv: Any) -> Any:
    def parse(text: str) -> Any:
        return None if text.strip().lower() in ("none", "") else conv(text)

    parse.__name__ = getattr(conv, "__name__", "value")
    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one flag per :class:`formation_env.training.ppo.Args` field to ``parser``."""
    from formation_env.training.ppo import Args, field_docs

    docs = field_docs(Args)
    hints = typing.get_type_hints(Args)
    for f in dataclasses.fields(Args):
        hint = hints[f.name]
        flag = "--" + f.name.replace("_", "-")
        names = [flag, "--timesteps"] if f.name == "total_timesteps" else [flag]
        default = f.default
        help_text = f"{docs.get(f.name, '')} (default: {default})"
        origin = typing.get_origin(hint)
        args_ = typing.get_args(hint)
        if hint is bool:
            parser.add_argument(
                *names, dest=f.name, type=_bool, default=default, metavar="BOOL", help=help_text
            )
        elif origin is tuple:
            parser.add_argument(
                *names, dest=f.name, type=int, nargs="+", default=default, help=help_text
            )
        else:
            base = next((a for a in args_ if a is not type(None)), hint) if args_ else hint
            conv = _optional(base) if type(None) in args_ else base
            parser.add_argument(*names, dest=f.name, type=conv, default=default, help=help_text)


def args_from_namespace(ns: argparse.Namespace) -> Any:
    """Build :class:`formation_env.training.ppo.Args` from parsed flags."""
    from formation_env.training.ppo import Args

    values = {f.name: getattr(ns, f.name) for f in dataclasses.fields(Args) if hasattr(ns, f.name)}
    if isinstance(values.get("net_arch"), list):
        values["net_arch"] = tuple(values["net_arch"])
    return Args(**values)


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
    from formation_env.commands._io import TRAIN_HINT, check_writable, preflight_policies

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
