"""Throughput of the dynamic formation tasks against the static one, in one run.

Run: ``python -m benchmarks.bench_dynamic [--num-envs 1024] [--steps 100]``. Each task's
native vector env (B swarms of six unicycles) takes random actions for ``steps`` steps
after ``warmup`` untimed ones (compilation, first allocations); the envs step in turn, one
step each (so that a busy machine slows every task alike). The figure is env-steps/s
(B × steps / seconds) of the best of ``rounds`` rounds, and the ratio is the static
task's over each dynamic one's. All four step with the fused kernel: the dynamic tasks with the
geometry mapped into each swarm's shape frame and back (while every swarm has the same
target shape, as here, where all run in lockstep).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from formation_env.envs.vector_env import FormationVectorEnv
from formation_env.task.registry import get_task, tasks_with

__all__ = ["TASKS", "main", "run_benchmark"]

#: the static reference first, then the registry's dynamic tasks (newest version of each)
TASKS: tuple[str, ...] = ("star6_v1", *(t.name for t in tasks_with("dynamic", latest=True)))


def run_benchmark(
    num_envs: int = 1024, steps: int = 100, warmup: int = 10, rounds: int = 3
) -> dict[str, Any]:
    """Measure every task of :data:`TASKS` in this process; return the figures.

    The envs step in turn, one step each, and each step's time is added to its task's
    total: a machine whose load changes slows every task alike.
    """
    envs = {t: FormationVectorEnv(num_envs, **get_task(t).env_kwargs) for t in TASKS}
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (8,) + envs[TASKS[0]].action_space.shape).astype(np.float32)
    for env in envs.values():
        env.reset(seed=0)
        for k in range(warmup):
            env.step(acts[k % 8])
    best = {t: np.inf for t in TASKS}
    for _ in range(rounds):
        total = dict.fromkeys(TASKS, 0.0)
        for k in range(steps):
            for t, env in envs.items():
                t0 = time.perf_counter()
                env.step(acts[k % 8])
                total[t] += time.perf_counter() - t0
        best = {t: min(best[t], total[t]) for t in TASKS}
    for env in envs.values():
        env.close()
    rates = {t: num_envs * steps / best[t] for t in TASKS}
    static = rates[TASKS[0]]
    return {
        "num_envs": num_envs,
        "n_robots": 6,
        "steps": steps,
        "rounds": rounds,
        "env_steps_per_s": rates,
        "static_over_dynamic": {t: static / r for t, r in rates.items() if t != TASKS[0]},
    }


def main(argv: list[str] | None = None) -> int:
    """Print the figures (JSON with ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out = run_benchmark(args.num_envs, args.steps, args.warmup, args.rounds)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for t, r in out["env_steps_per_s"].items():
        ratio = out["static_over_dynamic"].get(t)
        tail = "" if ratio is None else f"  static / this = {ratio:.2f}x"
        print(f"{t:>14}  ({args.num_envs}, 6)  {r:12,.0f} env-steps/s{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
