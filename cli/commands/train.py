"""``formation-env train``: the PPO recipe of :mod:`formation_env.training.ppo` from the
command line.

Every field of :class:`formation_env.training.ppo.Args` is a flag (``--num-swarms``,
``--w-spring`` ...), with the field's docstring as help; ``--timesteps`` is short for
``--total-timesteps``.
stable-baselines3 is imported only when the command runs, so ``formation-env --help``
works without the training extras.

The flags come from the dataclass through :mod:`formation_env.training.flags` (the
recipe owns its flags; why argparse rather than tyro is said there).

``--backend rllib`` runs the RLlib recipe of :mod:`formation_env.training.rllib_ppo` instead
(the rllib extra): its own flags (``--num-env-runners``, ``--address`` ...) come from its
args dataclass the same way, and each recipe refuses the flags that only the other one has.

Example::

    formation-env train --task Ellipse5-v2 --timesteps 3000000 --seed 0 --out runs/
    formation-env train --backend rllib --task Ellipse5-v2 --num-env-runners 2 --out runs/
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from formation_env.cli.commands._io import CommandError

__all__ = [
    "add_parser",
    "add_arguments",
    "add_dataclass_arguments",
    "args_from_namespace",
    "dataclass_from_namespace",
    "run",
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one flag per :class:`formation_env.training.ppo.Args` field to ``parser``."""
    from formation_env.training.ppo import Args

    add_dataclass_arguments(parser, Args)


def add_dataclass_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    *,
    skip: frozenset[str] = frozenset(),
    suppress_defaults: bool = False,
) -> None:
    """One flag per field of a recipe's args dataclass (:mod:`formation_env.training.flags`),
    with ``--timesteps`` short for ``--total-timesteps``."""
    from formation_env.training.flags import add_arguments as add_flags
    from formation_env.training.ppo import WEIGHT_ALIASES

    add_flags(
        parser, cls, aliases={"total_timesteps": ("--timesteps",), **WEIGHT_ALIASES}, skip=skip,
        suppress_defaults=suppress_defaults,
    )  # fmt: skip


def dataclass_from_namespace(cls: type, ns: argparse.Namespace) -> Any:
    """An instance of the args dataclass ``cls`` from parsed flags (absent ones: defaults)."""
    from formation_env.training.flags import from_namespace

    return from_namespace(ns, cls)


def args_from_namespace(ns: argparse.Namespace) -> Any:
    """Build :class:`formation_env.training.ppo.Args` from parsed flags."""
    from formation_env.training.ppo import Args

    return dataclass_from_namespace(Args, ns)


#: what ``formation-env train --help`` says (the module docstring is for developers)
USER_HELP = """\
Train one PPO policy shared by every robot of the swarm (stable-baselines3; with
--backend rllib, Ray RLlib). Each robot acts on its own local observation.

The run goes to OUT/RUN_NAME/: checkpoints, the best checkpoint on held-out seeds,
the learning curve and the arguments. Evaluate the result with
  formation-env evaluate --policy ppo:OUT/RUN_NAME/final.zip --task TASK

The default task is Ellipse5-v2. The reward, the episode length and the success
criterion are the task's: a v2 task's reward is the one PPO learns from, so
  formation-env train --task Star6-v2 --timesteps 5000000
is the whole recipe. --w-TERM changes the weight of one reward term of the task
(distance, spring, collision, effort, tracking, geometric, precision, proximity,
spacing, spacing-precision); the others keep the task's weights.

--timesteps is short for --total-timesteps (robot-steps: one step of one robot).
Flags marked (rllib) belong to --backend rllib only.
"""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``train`` on the CLI's subparsers."""
    parser = subparsers.add_parser(
        "train",
        help="train a shared PPO policy (stable-baselines3)",
        description=USER_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--backend",
        choices=("sb3", "rllib"),
        default="sb3",
        help="sb3: stable-baselines3 (default); rllib: Ray RLlib (needs the rllib extra), on "
        "this machine or a Ray cluster (--address); its own flags are marked (rllib)",
    )
    try:
        add_arguments(parser)
        _add_rllib_arguments(parser)
    except ImportError:  # training extras missing: keep the CLI usable
        parser.add_argument("rest", nargs=argparse.REMAINDER)
    parser.set_defaults(func=run)
    return parser


def _add_rllib_arguments(parser: argparse.ArgumentParser) -> None:
    """The RLlib recipe's flags that the SB3 recipe lacks (left out of the namespace when not
    given, so that the SB3 recipe can refuse them)."""
    from formation_env.training import ppo, rllib_ppo

    shared = frozenset(f.name for f in dataclasses.fields(ppo.Args))
    group = parser.add_argument_group("(rllib) flags of --backend rllib only")
    add_dataclass_arguments(group, rllib_ppo.Args, skip=shared, suppress_defaults=True)


def _rllib_args(ns: argparse.Namespace) -> Any:
    """The RLlib recipe's Args; SB3-only flags that were changed are refused."""
    from formation_env.training import ppo, rllib_ppo

    own = {f.name for f in dataclasses.fields(rllib_ppo.Args)}
    for f in dataclasses.fields(ppo.Args):
        if f.name not in own and getattr(ns, f.name, f.default) != f.default:
            flag = "--" + f.name.replace("_", "-")
            raise CommandError(f"{flag} is a flag of the SB3 recipe; --backend rllib has none")
    return dataclass_from_namespace(rllib_ppo.Args, ns)


def _run_rllib(ns: argparse.Namespace) -> int:
    from formation_env.cli.commands._io import check_writable
    from formation_env.training.rllib_ppo import train, validate_args

    train_args = _rllib_args(ns)
    validate_args(train_args)  # before Ray starts or the run folder exists
    check_writable(train_args.out)
    from formation_env.ray_backend import import_ray

    import_ray()
    res = train(train_args)
    print(f"run directory: {res.run_dir}")
    print(f"final checkpoint: {res.final_path} (evaluate it with --policy rllib:PATH)")
    print(f"robot-steps: {res.num_timesteps}, training wall time: {res.wall_s:.1f} s")
    if res.history:
        last = res.history[-1]
        print(
            f"last evaluation: success {last['success_rate']:.2f}, "
            f"final distance {last['final_mean_distance']:.4f}"
        )
    return 0


def _check_resume_steps(resume: str, total: int) -> None:
    """Refuse a resume whose ``--timesteps`` the checkpoint has already done.

    Why: the count is the run's total, not the steps to add; at or below the
    checkpoint's own count the recipe trains nothing, copies the checkpoint to
    ``final.zip`` and reports success.
    """
    from formation_env.training.policy import check_checkpoint

    done = int(check_checkpoint(resume)["num_timesteps"])
    if total <= done:
        raise CommandError(
            f"--timesteps {total} is not more than the {done} robot-steps checkpoint "
            f"{resume!r} has done: nothing would be trained (on --resume it is the run's "
            f"total; give more than {done})"
        )


def run(args: argparse.Namespace) -> int:
    """Train, print where the checkpoints went and the wall time."""
    from formation_env.cli.commands._io import TRAIN_HINT, check_writable, preflight_policies

    if getattr(args, "backend", "sb3") == "rllib":
        return _run_rllib(args)
    from formation_env.training import ppo, rllib_ppo

    sb3_fields = {f.name for f in dataclasses.fields(ppo.Args)}
    for f in dataclasses.fields(rllib_ppo.Args):
        if f.name not in sb3_fields and f.name in vars(args):  # given (no default is stored)
            raise CommandError(f"--{f.name.replace('_', '-')} is a flag of --backend rllib")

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
        _check_resume_steps(train_args.resume, train_args.total_timesteps)
    res = train(train_args)
    print(f"run directory: {res.run_dir}")
    print(f"final checkpoint: {res.final_path}")
    if res.best_path is not None:
        print(f"best checkpoint (held-out seeds): {res.best_path}")
    print(f"robot-steps: {res.num_timesteps}, training wall time: {res.wall_s:.1f} s")
    if res.history:
        last = res.history[-1]
        # the harness's keys; a task without a spacing (v0) has no spacing error
        spacing = last.get("final_spacing_error", float("nan"))
        error = (
            f"final spacing error {spacing:.4f}"
            if spacing == spacing
            else f"final spring error {last.get('final_saturated_spring_error', float('nan')):.4f}"
        )
        print(
            f"last evaluation: success {last['success_rate']:.2f}, "
            f"final distance {last['final_mean_distance']:.4f}, {error}"
        )
    return 0
