"""``formation-env render``: animate one episode of a task into a GIF (for the README).

The robots are driven by the analytic reference policy
(``baselines.AnalyticPolicy(env, mode="robust")``) when it is importable, else by random
actions (``--policy random``), or by zero actions (``--policy zero``).

Example::

    formation-env render --task star6 --out docs/figures/star6.gif
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np

__all__ = ["add_parser", "run", "TASKS", "task_kwargs", "make_policy", "render_episode"]


def _task_names() -> dict[str, str]:
    from formation_env.task.registry import TASKS

    return {t.name: t.name for t in TASKS.values()}


#: task name (as typed on the command line) -> its registry name (ids are accepted too)
TASKS: dict[str, str] = _task_names()


def task_kwargs(task: str) -> dict[str, Any]:
    """The keyword arguments of ``task`` (``star6``, ``Star6-v1``, ``singlerobot`` …)."""
    from formation_env.task.registry import get_task

    return dict(get_task(task).env_kwargs)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``render`` subcommand."""
    p = subparsers.add_parser("render", help="animate an episode of a task into a GIF")
    p.add_argument("--task", default="star6", help=f"one of {sorted(TASKS)} (default star6)")
    p.add_argument("--out", default="docs/figures/star6.gif", help="output GIF path")
    p.add_argument("--steps", type=int, default=400, help="environment steps (default 400 = 20 s)")
    p.add_argument("--frame-skip", type=int, default=4, help="keep every k-th frame (default 4)")
    p.add_argument("--fps", type=int, default=12, help="GIF frame rate (default 12)")
    p.add_argument("--size", type=int, default=384, help="frame width = height in pixels")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument(
        "--policy",
        choices=("auto", "analytic", "random", "zero"),
        default="auto",
        help="auto: the analytic policy when importable, else random actions",
    )
    p.set_defaults(func=run)


def _analytic_policy_class() -> Any:
    """``baselines.AnalyticPolicy`` or ``None`` when the baselines are not importable."""
    try:
        from baselines import AnalyticPolicy  # type: ignore[import-not-found]
    except ImportError:
        try:
            from baselines.analytic import AnalyticPolicy  # type: ignore[import-not-found]
        except ImportError:
            return None
    return AnalyticPolicy


def make_policy(name: str, env: Any) -> tuple[Any, str]:
    """Return ``(policy, label)``; a policy maps the obs dict to an action dict."""
    if name in ("auto", "analytic"):
        cls = _analytic_policy_class()
        if cls is not None:
            return cls(env, mode="robust"), "analytic"
        if name == "analytic":
            raise ImportError("--policy analytic needs baselines.AnalyticPolicy (not importable)")
    if name == "zero":
        return (lambda obs: {a: np.zeros(2, np.float32) for a in obs}), "zero"
    rng = np.random.default_rng(0)

    def random_policy(obs: dict[str, Any]) -> dict[str, Any]:
        return {a: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in obs}

    return random_policy, "random"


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
    pol, label = make_policy(policy, env)
    obs, _ = env.reset(seed=seed)
    if hasattr(pol, "reset"):
        pol.reset()
    frames = [env.render()]
    k = 0
    while env.agents:
        obs, *_ = env.step(_act(pol, obs, env.agents))
        k += 1
        if k % frame_skip == 0:
            frames.append(env.render())
    env.close()
    return frames, label


def run(args: argparse.Namespace) -> int:
    """Write the animation; returns the exit code."""
    from formation_env.rendering import save_gif

    if args.steps < 1 or args.frame_skip < 1 or args.fps < 1 or args.size < 16:
        raise SystemExit("--steps, --frame-skip, --fps must be >= 1 and --size >= 16")
    frames, label = render_episode(
        args.task, args.steps, args.seed, args.policy, args.size, args.frame_skip
    )
    out_dir = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(out_dir, exist_ok=True)
    save_gif(frames, args.out, fps=args.fps)
    print(f"wrote {args.out}: {len(frames)} frames, task {args.task}, policy {label}")
    return 0
