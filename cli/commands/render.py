"""``formation-env render``: animate one episode of a task into a GIF or an MP4.

Any policy that ``formation-env evaluate`` takes drives the robots (``reference``, the
default, ``paper``, ``random``, ``zero``, ``ppo:PATH``); imageio writes the file (GIF
through Pillow, MP4 through imageio-ffmpeg), chosen by the extension of ``--out``.

Example::

    formation-env render --task Star6-v1 --out runs/star6_v1.gif
    formation-env render --task Star6-v0 --policy ppo:star6 --out runs/star6_ppo.mp4
    formation-env render --task Star6-v1 --docs   # regenerate docs/figures/star6_v1.gif

An existing ``--out`` file is refused unless ``--force`` is given.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.cli.commands._io import (
    CommandError,
    atomic_path,
    check_writable,
    default_out,
    docs_folder,
    preflight_policies,
    require_memory,
    require_positive,
)

__all__ = ["add_parser", "run", "TASKS", "task_kwargs", "make_policy", "render_episode"]


def _task_names() -> dict[str, str]:
    from formation_env.task.registry import TASKS

    return {t.name: t.name for t in TASKS.values()}


#: task name (as typed on the command line) -> its registry name (ids are accepted too)
TASKS: dict[str, str] = _task_names()
#: frame sizes in pixels: below 16 nothing is legible; above 4096 a frame is larger than any
#: screen (and at 100,000 the renderer's surface is more than pygame can allocate)
_MIN_SIZE, _MAX_SIZE = 16, 4096
#: the task and policy of a plain ``render``
DEFAULT_TASK = "Star6-v1"
DEFAULT_POLICY = "reference"


def task_kwargs(task: str) -> dict[str, Any]:
    """The keyword arguments of ``task`` (``Star6-v1``, ``star6_v1``, ``SingleRobot-v0`` …)."""
    from formation_env.task.registry import get_task

    return dict(get_task(task).env_kwargs)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``render`` subcommand."""
    from formation_env.task.registry import TASKS as SPECS

    ids = [t.gym_id for t in SPECS.values() if t.gym_id]
    p = subparsers.add_parser(
        "render",
        help="animate an episode of a task into a GIF or MP4",
        description="Run one episode of a task with a policy and write it as an animation.",
    )
    p.add_argument(
        "--task",
        default=DEFAULT_TASK,
        metavar="ID",
        help=f"task id: {', '.join(ids)} (or its name, e.g. star6_v1; default {DEFAULT_TASK})",
    )
    p.add_argument(
        "--out",
        default=None,
        help="output file, .gif or .mp4 (default: runs/render-TIME/TASK.gif)",
    )
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument(
        "--docs",
        action="store_true",
        help="write the repository's own docs/figures/TASK.gif (source checkout only)",
    )
    p.add_argument("--steps", type=int, default=400, help="environment steps (default 400 = 20 s)")
    p.add_argument("--frame-skip", type=int, default=4, help="keep every k-th frame (default 4)")
    p.add_argument("--fps", type=int, default=12, help="frame rate (default 12)")
    p.add_argument("--size", type=int, default=384, help="frame width = height in pixels")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument(
        "--policy",
        default=DEFAULT_POLICY,
        metavar="SPEC",
        help=f"reference (default), paper, random, zero, ppo:PATH or rllib:PATH, as for "
        f"evaluate (default {DEFAULT_POLICY})",
    )
    p.set_defaults(func=run)


def make_policy(name: str, env: Any) -> tuple[Any, str]:
    """Return ``(policy, label)`` for a policy spec of ``evaluate`` (see ``--policy``)."""
    from formation_env.baselines.specs import load_policy_spec, policy_label

    return load_policy_spec(name, env), policy_label(name)


def _act(policy: Any, obs: dict[str, Any], agents: list[str]) -> dict[str, Any]:
    out = policy.act(obs) if hasattr(policy, "act") else policy(obs)
    if isinstance(out, dict):
        return out
    arr = np.asarray(out, dtype=np.float32).reshape(len(agents), 2)
    return dict(zip(agents, arr))


def render_episode(
    task: str, steps: int, seed: int, policy: str, size: int, frame_skip: int
) -> tuple[list[np.ndarray], str]:
    """Run one episode and return its frames and the policy label."""
    from formation_env.core.api import CoreRenderer
    from formation_env.envs.pettingzoo_env import FormationParallelEnv

    kwargs = task_kwargs(task)
    kwargs["max_cycles"] = max(int(steps), 1)
    env = FormationParallelEnv(render_mode="rgb_array", **kwargs)
    env._render = CoreRenderer(env.core, "rgb_array", width=size, height=size)
    obs, _ = env.reset(seed=seed)
    pol, label = make_policy(policy, env)
    if hasattr(pol, "reset"):
        pol.reset(seed=seed)
    frames = [env.render()]
    k = 0
    while env.agents:
        obs, *_ = env.step(_act(pol, obs, env.agents))
        k += 1
        if k % frame_skip == 0:
            frames.append(env.render())
    env.close()
    return frames, label


def _validate(args: argparse.Namespace) -> Path:
    """Check every option before the episode; returns the output file."""
    from formation_env.baselines.specs import policy_factory
    from formation_env.rendering import require_pygame, require_video_writer

    task_kwargs(args.task)
    require_positive("--steps", args.steps, integer=True)
    require_positive("--frame-skip", args.frame_skip, integer=True)
    require_positive("--fps", args.fps, integer=True)
    if not _MIN_SIZE <= args.size <= _MAX_SIZE:
        raise CommandError(f"--size must be {_MIN_SIZE} to {_MAX_SIZE} pixels, got {args.size}")
    frames = args.steps // args.frame_skip + 1
    require_memory(
        frames * args.size * args.size * 3,
        f"{frames} frames (--steps {args.steps} / --frame-skip {args.frame_skip} + 1) of "
        f"{args.size} x {args.size} RGB pixels",
        "use a smaller --size, fewer --steps or a larger --frame-skip",
    )
    if args.seed < 0:
        raise CommandError(f"--seed must be >= 0, got {args.seed}")
    from formation_env.baselines.tasks import task_label, task_stem
    from formation_env.task.registry import get_task

    name = f"{task_stem(task_label(get_task(args.task)))}.gif"
    if getattr(args, "docs", False):
        if args.out is not None:
            raise CommandError("--docs writes docs/figures/TASK.gif: drop --out (or --docs)")
        out = docs_folder("figures") / name
    elif args.out is None:
        folder, _ = default_out("render")
        out = folder / name
    else:
        out = Path(args.out)
        if not out.suffix:
            raise CommandError(
                f"--out {args.out!r} has no extension: give a file name ending in .gif or .mp4"
            )
        if out.is_dir():
            raise CommandError(f"--out {args.out!r} is a folder: give a .gif or .mp4 file name")
        if out.exists() and not getattr(args, "force", False):
            raise CommandError(
                f"--out {args.out!r} already exists: give another file name, or add --force "
                "to replace it"
            )
    check_writable(out.parent)
    require_video_writer(out)
    require_pygame()
    spec = args.policy  # former names (auto, robust, analytic) are aliases in specs
    policy_factory(spec)  # an unknown name fails now, listing the known ones
    preflight_policies([spec], "formation-env render")
    return out


def run(args: argparse.Namespace) -> int:
    """Write the animation; returns the exit code."""
    from formation_env.rendering import save_video

    out = _validate(args)
    frames, label = render_episode(
        args.task, args.steps, args.seed, args.policy, args.size, args.frame_skip
    )
    with atomic_path(out) as tmp:
        save_video(frames, tmp, fps=args.fps)
    from formation_env.baselines.tasks import task_label
    from formation_env.task.registry import get_task

    print(
        f"wrote {out}: {len(frames)} frames, task {task_label(get_task(args.task))}, policy {label}"
    )
    return 0
