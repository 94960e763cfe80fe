"""Training throughput: env-steps/s of the PPO recipe and the environment's share of it.

Run: ``python -m benchmarks.bench_training [--task ellipse5] [--timesteps 400000]``.

It trains the recipe's default configuration (:class:`formation_env.training.ppo.Args`) for a fixed
number of robot-steps with evaluation, checkpoints, TensorBoard and the progress bar off,
and times three things inside the same run: the whole ``learn`` call, the adapter's
``reset``/``step_wait`` (the simulator: core step, observation, rewards, the info
dicts SB3 needs) and, for reference, the wrappers above it (VecMonitor and
VecNormalize). The target is an env share of at most 10 %: the batched core should not
be what training waits for.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from typing import Any

__all__ = ["run_benchmark", "main"]


class _Timer:
    """Wraps a bound method and accumulates its wall time."""

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        self.total = 0.0
        self.calls = 0

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.total += time.perf_counter() - t0
            self.calls += 1


def run_benchmark(
    task: str = "ellipse5", timesteps: int = 400_000, seed: int = 0
) -> dict[str, Any]:
    """Train for ``timesteps`` robot-steps and return the timing breakdown."""
    import torch

    from formation_env.training.ppo import Args, build_model, make_env

    torch.set_num_threads(1)
    args = dataclasses.replace(
        Args(task=task, seed=seed, total_timesteps=timesteps),
        eval_freq=0,
        checkpoint_freq=0,
        progress_bar=False,
        tensorboard=False,
    )
    venv = make_env(args, seed=seed)
    adapter = venv.venv.venv  # VecNormalize -> VecMonitor -> FormationSB3VecEnv
    outer = _Timer(venv.step_wait)
    venv.step_wait = outer  # type: ignore[method-assign]
    step_t = _Timer(adapter.step_wait)
    reset_t = _Timer(adapter.reset)
    adapter.step_wait = step_t  # type: ignore[method-assign]
    adapter.reset = reset_t  # type: ignore[method-assign]
    model = build_model(args, venv)
    model.learn(args.n_steps * venv.num_envs)  # warm-up: numba caches, torch kernels
    step_t.total = reset_t.total = outer.total = 0.0
    t0 = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    env_s = step_t.total + reset_t.total
    return {
        "task": task,
        "num_envs (robot slots)": int(venv.num_envs),
        "robot_steps": int(timesteps),
        "wall_s": wall,
        "env_steps_per_s": timesteps / wall,
        "env_s": env_s,
        "env_share": env_s / wall,
        "wrappers_share": (outer.total - step_t.total) / wall,
        "sim_robot_steps_per_s": timesteps / env_s if env_s > 0 else float("inf"),
        "torch_threads": torch.get_num_threads(),
    }


def main(argv: list[str] | None = None) -> int:
    """Print the breakdown as JSON."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="ellipse5")
    parser.add_argument("--timesteps", type=int, default=400_000)
    parser.add_argument("--seed", type=int, default=0)
    ns = parser.parse_args(argv)
    res = run_benchmark(ns.task, ns.timesteps, ns.seed)
    print(json.dumps(res, indent=1))
    share = res["env_share"]
    print(f"env share of training wall time: {share:.1%} (target <= 10%)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
