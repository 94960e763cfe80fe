"""Ray on one machine: RLlib training throughput against SB3, Ray evaluation against local.

Run (in the rllib extra's environment):
``python -m benchmarks.bench_rllib [--task ellipse5_v1] [--iterations 4] [--json]``.

Three measurements, each on the same task:

- **training**: robot-steps/s of the RLlib recipe (:mod:`formation_env.training.rllib_ppo`,
  its default batch of 20,480 robot-steps per iteration, evaluation and checkpoints off),
  over the iterations after the first (which includes the env runners' start), for a few
  runner layouts; and of the SB3 recipe (:mod:`formation_env.training.ppo`, its defaults)
  for the same robot-steps. The ratio is the price of RLlib's generality on one machine.
- **env stepping**: B swarms stepped as B PettingZoo env copies (what an RLlib env runner
  with ``num_envs_per_env_runner = B`` steps) against one batched core stepping all B in one
  fused call (what a batched-core RLlib env would step), robot-steps/s.
- **evaluation**: ``compare`` locally against ``compare_ray`` with 1 and 2 Ray tasks, on
  the same seeds (the results are identical; the Ray start is timed separately).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from typing import Any

import numpy as np

__all__ = ["bench_rllib_training", "bench_sb3_training", "bench_env_stepping", "bench_eval"]


def bench_rllib_training(
    task: str, iterations: int, num_env_runners: int, num_envs_per_runner: int
) -> dict[str, Any]:
    """Robot-steps/s of the RLlib recipe over ``iterations`` after a warm-up iteration."""
    from formation_env.training.rllib_env import register_rllib_envs
    from formation_env.training.rllib_ppo import Args, _counters, build_config

    register_rllib_envs()
    args = Args(task=task, num_env_runners=num_env_runners, num_envs_per_runner=num_envs_per_runner)
    t0 = time.perf_counter()
    algo = build_config(args).build_algo()
    build_s = time.perf_counter() - t0
    try:
        first = algo.train()
        steps0 = _counters(first)[0]
        t1 = time.perf_counter()
        for _ in range(iterations):
            result = algo.train()
        wall = time.perf_counter() - t1
        steps = _counters(result)[0] - steps0
        timers = result.get("timers", {})
    finally:
        algo.stop()
    return {
        "backend": "rllib",
        "num_env_runners": num_env_runners,
        "num_envs_per_runner": num_envs_per_runner,
        "build_s": round(build_s, 1),
        "robot_steps": steps,
        "wall_s": round(wall, 2),
        "robot_steps_per_s": round(steps / wall),
        "sample_s_per_iter": round(float(timers.get("env_runner_sampling_timer", np.nan)), 2),
        "learn_s_per_iter": round(float(timers.get("learner_update_timer", np.nan)), 2),
    }


def bench_sb3_training(task: str, robot_steps: int) -> dict[str, Any]:
    """Robot-steps/s of the SB3 recipe (its defaults) for ``robot_steps``."""
    from formation_env.training.ppo import Args, train

    with tempfile.TemporaryDirectory() as tmp:
        args = dataclasses.replace(
            Args(task=task, total_timesteps=robot_steps, out=tmp, run_name="bench"),
            eval_freq=0,
            checkpoint_freq=0,
            progress_bar=False,
            tensorboard=False,
        )
        res = train(args)
    return {
        "backend": "sb3",
        "robot_steps": res.num_timesteps,
        "wall_s": round(res.wall_s, 2),
        "robot_steps_per_s": round(res.num_timesteps / res.wall_s),
    }


def bench_env_stepping(task: str, swarms: int, steps: int = 200) -> dict[str, Any]:
    """B PettingZoo env copies against one batched core of B swarms, robot-steps/s."""
    import formation_env
    from formation_env.config import TaskConfig
    from formation_env.core.sim import FormationCore
    from formation_env.training.ppo import task_env_kwargs

    kwargs = task_env_kwargs(task)
    envs = [formation_env.parallel_env(**kwargs) for _ in range(swarms)]
    for i, env in enumerate(envs):
        env.reset(seed=i)
    agents = envs[0].possible_agents
    n = len(agents)
    zero = {a: np.zeros(2, dtype=np.float32) for a in agents}
    for env in envs:
        env.step(zero)
    t0 = time.perf_counter()
    for _ in range(steps):
        for env in envs:
            env.step(zero)
    copies = time.perf_counter() - t0
    core = FormationCore(TaskConfig.from_kwargs(**kwargs), swarms)
    core.reset([np.random.default_rng(i) for i in range(swarms)])
    actions = np.zeros((swarms, n, 2))
    core.step(actions)
    t0 = time.perf_counter()
    for _ in range(steps):
        core.step(actions)
    batched = time.perf_counter() - t0
    robot_steps = steps * swarms * n
    return {
        "swarms": swarms,
        "copies_robot_steps_per_s": round(robot_steps / copies),
        "batched_robot_steps_per_s": round(robot_steps / batched),
        "speedup": round(copies / batched, 1),
    }


def bench_eval(task: str, episodes: int) -> list[dict[str, Any]]:
    """``compare`` locally and over 1 and 2 Ray tasks (identical results), seconds."""
    from formation_env.baselines.distributed import compare_ray
    from formation_env.baselines.evaluate import compare

    seeds = list(range(episodes))
    policies = ["robust"]
    compare(policies, task, seeds)  # warm: compiled kernels, shape tables
    t0 = time.perf_counter()
    local = compare(policies, task, seeds)
    rows = [{"backend": "local", "workers": 1, "wall_s": round(time.perf_counter() - t0, 2)}]
    for workers in (1, 2):
        compare_ray(policies, task, seeds, workers=workers)  # warm the workers
        t0 = time.perf_counter()
        dist = compare_ray(policies, task, seeds, workers=workers)
        wall = time.perf_counter() - t0
        same = all(dist[k].episodes == local[k].episodes for k in local)
        rows.append(
            {"backend": "ray", "workers": workers, "wall_s": round(wall, 2), "identical": same}
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run the three measurements and print them (a table, or JSON with ``--json``)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_rllib")
    parser.add_argument("--task", default="ellipse5_v1")
    parser.add_argument("--iterations", type=int, default=4, help="timed RLlib iterations")
    parser.add_argument("--episodes", type=int, default=256, help="evaluation seeds")
    parser.add_argument("--num-cpus", type=int, default=2, help="CPUs of the embedded Ray")
    parser.add_argument("--json", action="store_true")
    ns = parser.parse_args(argv)
    from formation_env.ray_backend import init_ray

    t0 = time.perf_counter()
    init_ray(num_cpus=ns.num_cpus)
    ray_start_s = round(time.perf_counter() - t0, 1)
    training = [
        bench_rllib_training(ns.task, ns.iterations, runners, envs)
        for runners, envs in ((0, 1), (1, 1), (1, 4))
    ]
    training.append(bench_sb3_training(ns.task, max(training[0]["robot_steps"], 327_680)))
    stepping = [bench_env_stepping(ns.task, b) for b in (1, 4, 32)]
    evaluation = bench_eval(ns.task, ns.episodes)
    out = {
        "task": ns.task,
        "ray_start_s": ray_start_s,
        "training": training,
        "env_stepping": stepping,
        "eval": evaluation,
    }
    if ns.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"task {ns.task}, Ray start {ray_start_s} s")
        for section in ("training", "env_stepping", "eval"):
            print(section)
            for row in out[section]:
                print("  " + ", ".join(f"{k}={v}" for k, v in row.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
