"""RLlib on one machine: sampling and training throughput against SB3, and the learner's share.

Run (in the rllib extra's environment):
``python -m benchmarks.bench_rllib [--task Star6-v2] [--rounds 5] [--iterations 3] [--json]``.

Every figure is robot-steps per second of **process time** of this one process: Ray runs
embedded and the RLlib algorithms sample in the driver (``num_env_runners=0``), so all the
work measured is this process's, and the shared machine's load (wall time here swings 2x
within an hour) cancels out of the ratios. The contenders alternate within each round, and
the table gives the median over rounds and the spread (min-max).

- **sampling**: one rollout of the recipe's batch (12,288 robot-steps): SB3's
  ``collect_rollouts`` on the SB3 recipe's adapter (:mod:`formation_env.training.ppo`,
  32 swarms), RLlib's env runner ``sample()`` on the robot slots (the recipe's default
  layout, 32 swarms) and on the multi-agent route (``ParallelPettingZooEnv``, 4 swarms).
- **training**: whole iterations (rollout and PPO update, the recipes' defaults) for SB3
  and RLlib on the robot slots, and RLlib's learner share of its iteration (its
  ``learner_update_timer`` over the iteration's wall time).

The ratio to SB3 is taken within each round (the two ran back to back) and its median and
range over the rounds are reported. ``--runners 1 2 3 4`` measures instead whole iterations
against the number of env runner processes (wall time, the one figure that must be).

``formation-env train`` records each run's wall time; time to 90 % success of the two
recipes comes from their periodic evaluations (``docs/training.md``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from typing import Any

__all__ = [
    "Contender",
    "sb3_contenders",
    "rllib_contenders",
    "run_rounds",
    "runner_scaling",
    "main",
]


@dataclasses.dataclass
class Contender:
    """One measured thing: ``run()`` does the work and returns the robot-steps it did."""

    name: str
    run: Callable[[], int]
    close: Callable[[], None] = lambda: None
    extra: Callable[[], dict[str, float]] = dict


def _process_rate(contender: Contender) -> dict[str, float]:
    t0 = time.process_time()
    w0 = time.perf_counter()
    steps = contender.run()
    cpu = time.process_time() - t0
    wall = time.perf_counter() - w0
    return {"robot_steps": steps, "cpu_s": cpu, "wall_s": wall, **contender.extra()}


def sb3_contenders(task: str, tmp: str) -> list[Contender]:
    """SB3's rollout collection and its whole iteration on the recipe's adapter."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    from formation_env.training.ppo import Args, build_model, make_env

    torch.set_num_threads(1)
    args = dataclasses.replace(
        Args(task=task, total_timesteps=10**9, out=tmp, run_name="bench"),
        eval_freq=0,
        checkpoint_freq=0,
        progress_bar=False,
        tensorboard=False,
    )
    venv = make_env(args, seed=0)
    model = build_model(args, venv)
    model._setup_learn(10**9, CallbackList([]), reset_num_timesteps=True)
    callback = CallbackList([])
    callback.init_callback(model)
    batch = args.n_steps * venv.num_envs

    def sample() -> int:
        model.collect_rollouts(venv, callback, model.rollout_buffer, args.n_steps)
        return batch

    def iterate() -> int:
        model.collect_rollouts(venv, callback, model.rollout_buffer, args.n_steps)
        model.train()
        return batch

    return [
        Contender("SB3 sample", sample, venv.close),
        Contender("SB3 iteration", iterate),
    ]


def rllib_contenders(task: str) -> list[Contender]:
    """RLlib's env-runner sampling on both layouts, and its whole iteration on the slots."""
    import torch

    from formation_env.training.rllib_env import register_rllib_envs
    from formation_env.training.rllib_ppo import Args, build_config

    torch.set_num_threads(1)
    register_rllib_envs()
    out: list[Contender] = []
    slots = build_config(Args(task=task, num_env_runners=0, total_timesteps=10**9)).build_algo()
    multi = build_config(
        Args(task=task, num_env_runners=0, env_layout="multi_agent", num_envs_per_runner=4)
    ).build_algo()
    batch = Args().train_batch_size

    def sampler(algo: Any) -> Callable[[], int]:
        def sample() -> int:
            episodes = algo.env_runner.sample(num_timesteps=batch, explore=True)
            return sum(e.agent_steps() if hasattr(e, "agent_steps") else len(e) for e in episodes)

        return sample

    last: dict[str, float] = {}

    def iterate() -> int:
        result = slots.train()
        timers = result.get("timers", {})
        last["learner_share"] = float(timers.get("learner_update_timer", 0.0)) / max(
            float(timers.get("training_iteration", 0.0)), 1e-9
        )
        return batch

    out.append(Contender("RLlib slots sample", sampler(slots)))
    out.append(Contender("RLlib multi-agent sample", sampler(multi), multi.stop))
    out.append(Contender("RLlib slots iteration", iterate, slots.stop, lambda: dict(last)))
    return out


def run_rounds(contenders: list[Contender], rounds: int) -> dict[str, list[dict[str, float]]]:
    """Each contender once per round (a warm-up round first, not recorded)."""
    for c in contenders:
        c.run()
    records: dict[str, list[dict[str, float]]] = {c.name: [] for c in contenders}
    for _ in range(rounds):
        for c in contenders:
            records[c.name].append(_process_rate(c))
    return records


def runner_scaling(task: str, runners: list[int], iterations: int) -> list[dict[str, float]]:
    """Wall-clock robot-steps/s of whole PPO iterations against the number of env runners.

    Each runner is its own process stepping 32 swarms, so this is the one figure here in
    wall time (process time of the driver would miss the runners' work). The batch grows
    with the runners (each samples the recipe's 12,288 robot-steps per iteration).
    """
    import torch

    from formation_env.training.rllib_env import register_rllib_envs
    from formation_env.training.rllib_ppo import Args, build_config

    torch.set_num_threads(1)
    register_rllib_envs()
    rows = []
    for k in runners:
        batch = Args().train_batch_size * k
        args = Args(task=task, num_env_runners=k, train_batch_size=batch, total_timesteps=10**9)
        algo = build_config(args).build_algo()
        try:
            algo.train()  # warm-up: runners start, first compiled calls
            t0 = time.perf_counter()
            sample = learn = 0.0
            for _ in range(iterations):
                result = algo.train()
                timers = result.get("timers", {})
                sample += float(timers.get("env_runner_sampling_timer", 0.0))
                learn += float(timers.get("learner_update_timer", 0.0))
            wall = time.perf_counter() - t0
        finally:
            algo.stop()
        rows.append(
            {
                "env_runners": k,
                "robot_steps_per_s": round(batch * iterations / wall),
                "sampling_robot_steps_per_s": round(batch * iterations / max(sample, 1e-9)),
                "learner_share": round(learn / wall, 2),
            }
        )
    return rows


def _summary(rows: list[dict[str, float]]) -> dict[str, float]:
    rates = [r["robot_steps"] / r["cpu_s"] for r in rows]
    walls = [r["robot_steps"] / r["wall_s"] for r in rows]
    out = {
        "rounds": len(rows),
        "robot_steps_per_cpu_s": round(statistics.median(rates)),
        "min": round(min(rates)),
        "max": round(max(rates)),
        "robot_steps_per_wall_s": round(statistics.median(walls)),
    }
    if rows and "learner_share" in rows[0]:
        out["learner_share"] = round(statistics.median(r["learner_share"] for r in rows), 2)
    return out


def main(argv: list[str] | None = None) -> int:
    """Measure, print a table (or JSON) with the ratios to SB3's figures."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_rllib")
    parser.add_argument("--task", default="Star6-v2")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument(
        "--runners",
        type=int,
        nargs="*",
        default=[],
        help="also measure whole iterations with these numbers of env runners (wall time)",
    )
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations per --runners")
    parser.add_argument("--json", action="store_true")
    ns = parser.parse_args(argv)
    if ns.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {ns.rounds}")
    if any(k < 1 for k in ns.runners) or ns.iterations < 1:
        parser.error(f"--runners need values >= 1 and --iterations >= 1, got {ns.runners}")
    from formation_env.ray_backend import init_ray

    init_ray(num_cpus=max([2, *ns.runners]) + 1)
    if ns.runners:
        rows = runner_scaling(ns.task, ns.runners, ns.iterations)
        if ns.json:
            print(json.dumps({"task": ns.task, "runner_scaling": rows}, indent=1))
        else:
            print(f"{ns.task}: whole iterations against env runners (wall time)")
            for row in rows:
                print("  " + ", ".join(f"{k}={v}" for k, v in row.items()))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        contenders = sb3_contenders(ns.task, tmp) + rllib_contenders(ns.task)
        try:
            records = run_rounds(contenders, ns.rounds)
        finally:
            for c in contenders:
                c.close()
    table = {name: _summary(rows) for name, rows in records.items()}
    for name, row in table.items():
        # the ratio within each round (the contenders ran back to back), then its median
        peer = records["SB3 iteration" if name.endswith("iteration") else "SB3 sample"]
        ratios = [
            (r["robot_steps"] / r["cpu_s"]) / (p["robot_steps"] / p["cpu_s"])
            for r, p in zip(records[name], peer, strict=True)
        ]
        row["vs_sb3"] = round(statistics.median(ratios), 2)
        row["vs_sb3_min"] = round(min(ratios), 2)
        row["vs_sb3_max"] = round(max(ratios), 2)
    if ns.json:
        print(json.dumps({"task": ns.task, "results": table}, indent=1))
        return 0
    print(f"{ns.task}: robot-steps per CPU second, median over {ns.rounds} rounds [min, max]")
    for name, row in table.items():
        share = f", learner {row['learner_share']:.0%}" if "learner_share" in row else ""
        print(
            f"  {name:<26} {row['robot_steps_per_cpu_s']:>8,} [{row['min']:,}, {row['max']:,}]"
            f"  {row['vs_sb3']:.2f}x SB3 [{row['vs_sb3_min']:.2f}, {row['vs_sb3_max']:.2f}]{share}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
