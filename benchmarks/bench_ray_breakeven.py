"""Where the Ray backend pays: the work size above which a Ray run beats the local one.

Run (in the rllib extra's environment):
``python -m benchmarks.bench_ray_breakeven [--rounds 3] [--num-cpus 2] [--json]``.

Two commands, each at a few work sizes, the local run and the Ray run of the same work
alternated in every round (the order flips from round to round), in one process:

- ``evaluate --backend ray`` (:func:`formation_env.baselines.distributed.compare_ray`)
  against the local ``compare`` (its batched backend): the reference policy on
  ``--task``'s own episode length; the work is seeds x steps (episode-steps);
- ``basin --backend ray`` (:func:`formation_env.baselines.basin_ray.basin_study_ray`)
  against the local ``basin_study``: the paper's law on the star for ``--t-max``; the work
  is starts x steps (start-steps).

Ray is started once for each command, before its rounds (``init_ray``, embedded,
``--num-cpus`` CPUs, as the command starts it), and its start is timed separately, as is
the first Ray call's extra cost (its worker processes start and load the kernels) against
a second, warm one.
Every size reports the median and the spread (min-max) over the rounds, and the break-even
is found twice: for a Ray already running (a Python session, a cluster joined with
``--address``), and for a command that starts Ray itself (start and first-call costs
added to the Ray run). Between the largest size Ray loses at and the smallest it wins at
(from there on), the break-even is interpolated on log-log axes.

The results differ from machine to machine (and with what else runs on it): the constants
the command line warns with live in :mod:`formation_env.ray_breakeven`, with the machine
and the command that measured them.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["bench_ray_breakeven", "break_even", "measure_sizes", "ray_overheads"]


def _timed(fn: Callable[[], Any]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def measure_sizes(
    sizes: Sequence[int],
    local: Callable[[int], Any],
    ray: Callable[[int], Any],
    rounds: int,
    work: Callable[[int], int],
) -> list[dict[str, Any]]:
    """Wall times of ``local(size)`` and ``ray(size)``, alternated, ``rounds`` times each.

    Returns:
        One row per size: the work, every round's times, their medians and spreads.
    """
    times: dict[int, dict[str, list[float]]] = {s: {"local": [], "ray": []} for s in sizes}
    for r in range(rounds):
        for size in sizes:
            order = ("local", "ray") if r % 2 == 0 else ("ray", "local")
            for which in order:
                run = local if which == "local" else ray
                times[size][which].append(_timed(lambda run=run, size=size: run(size)))
    rows = []
    for size in sizes:
        t = times[size]
        rows.append(
            {
                "size": size,
                "work": work(size),
                "local_s": [round(x, 2) for x in t["local"]],
                "ray_s": [round(x, 2) for x in t["ray"]],
                "local_median_s": round(statistics.median(t["local"]), 2),
                "ray_median_s": round(statistics.median(t["ray"]), 2),
                "local_spread_s": round(max(t["local"]) - min(t["local"]), 2),
                "ray_spread_s": round(max(t["ray"]) - min(t["ray"]), 2),
                "ray_wins": sum(a > b for a, b in zip(t["local"], t["ray"])),
            }
        )
    return rows


def break_even(rows: Sequence[dict[str, Any]], extra_ray_s: float = 0.0) -> float | None:
    """The work above which the Ray run's median (plus ``extra_ray_s``) beats the local one.

    Ray must win at the largest size and at every size from the smallest winning one on;
    between that size and the one below it the break-even is interpolated on log-log axes
    (the ratio ray/local crossing 1). ``None``: Ray does not win at the largest size.
    At the smallest size already: that size's work (the break-even is no larger).
    """
    ratio = [(r["ray_median_s"] + extra_ray_s) / r["local_median_s"] for r in rows]
    if not rows or ratio[-1] >= 1.0:
        return None
    i = len(rows) - 1
    while i > 0 and ratio[i - 1] < 1.0:
        i -= 1
    if i == 0:
        return float(rows[0]["work"])
    w0, w1 = math.log(rows[i - 1]["work"]), math.log(rows[i]["work"])
    r0, r1 = math.log(ratio[i - 1]), math.log(ratio[i])
    return float(math.exp(w0 + (w1 - w0) * r0 / (r0 - r1)))


def ray_overheads(tiny: Callable[[], Any]) -> dict[str, float]:
    """The first Ray call's extra cost over a second one (worker start and kernel load)."""
    cold = _timed(tiny)
    warm = min(_timed(tiny) for _ in range(2))
    return {"first_call_s": round(cold, 2), "warm_call_s": round(warm, 2)}


def bench_ray_breakeven(
    task: str,
    seeds: Sequence[int],
    starts: Sequence[int],
    t_max: float,
    rounds: int,
    num_cpus: int,
) -> dict[str, Any]:
    """Measure both commands' break-even (see the module docstring)."""
    from formation_env.baselines.basin import basin_study
    from formation_env.baselines.basin_ray import basin_study_ray
    from formation_env.baselines.distributed import compare_ray
    from formation_env.baselines.evaluate import compare
    from formation_env.config import TaskConfig
    from formation_env.dynamics import DEFAULT_DT
    from formation_env.ray_backend import import_ray, init_ray
    from formation_env.shapes import get_shape
    from formation_env.training.ppo import task_env_kwargs

    kwargs = task_env_kwargs(task)
    steps = TaskConfig.from_kwargs(**kwargs).max_cycles
    shape = get_shape("star")
    basin_steps = int(round(t_max / DEFAULT_DT))
    policies = ["robust"]

    def eval_local(n: int) -> Any:
        return compare(policies, kwargs, list(range(n)))

    def eval_ray(n: int) -> Any:
        return compare_ray(policies, kwargs, list(range(n)))

    def basin_local(n: int) -> Any:
        return basin_study(shape, "paper", n, np.random.default_rng(0), t_max=t_max)

    def basin_ray(n: int) -> Any:
        return basin_study_ray(shape, "paper", n, np.random.default_rng(0), t_max=t_max)

    compare(policies, kwargs, [0, 1], max_cycles=20)  # compiled kernels, shape tables: warm
    basin_study(shape, "paper", 8, np.random.default_rng(0), t_max=1.0)
    out: dict[str, Any] = {
        "task": task,
        "episode_steps": steps,
        "basin_steps": basin_steps,
        "num_cpus": num_cpus,
        "rounds": rounds,
    }
    sections = (
        ("evaluate", seeds, eval_local, eval_ray, steps, lambda: eval_ray_tiny()),
        ("basin", starts, basin_local, basin_ray, basin_steps, lambda: basin_ray_tiny()),
    )

    def eval_ray_tiny() -> Any:
        return compare_ray(policies, kwargs, [0, 1], max_cycles=20)

    def basin_ray_tiny() -> Any:
        return basin_study_ray(shape, "paper", 8, np.random.default_rng(0), t_max=1.0)

    for name, sizes, local, ray, per, tiny in sections:
        # a fresh Ray for each command, as each command line starts its own
        if import_ray().is_initialized():
            import_ray().shutdown()
        t0 = time.perf_counter()
        init_ray(num_cpus=num_cpus)
        start_s = round(time.perf_counter() - t0, 2)
        first = ray_overheads(tiny)
        rows = measure_sizes(sizes, local, ray, rounds, lambda n, per=per: n * per)
        start_cost = start_s + max(0.0, first["first_call_s"] - first["warm_call_s"])
        out[name] = {
            "ray_start_s": start_s,
            **first,
            "rows": rows,
            "break_even_running": break_even(rows),
            "break_even_with_start": break_even(rows, start_cost),
            "start_cost_s": round(start_cost, 2),
        }
    return out


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def main(argv: list[str] | None = None) -> int:
    """Run the measurements and print them (a table, or JSON with ``--json``)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_ray_breakeven")
    parser.add_argument("--task", default="Star6-v2", help="evaluation task (its own length)")
    parser.add_argument("--seeds", type=_ints, default=[16, 64, 256, 1024], help="sizes")
    parser.add_argument("--starts", type=_ints, default=[1000, 4000, 16000], help="sizes")
    parser.add_argument("--t-max", type=float, default=20.0, help="basin time budget (s)")
    parser.add_argument("--rounds", type=int, default=3, help="alternated rounds per size")
    parser.add_argument("--num-cpus", type=int, default=2, help="CPUs of the embedded Ray")
    parser.add_argument("--json", action="store_true")
    ns = parser.parse_args(argv)
    if ns.rounds < 1:
        raise ValueError(f"--rounds must be >= 1, got {ns.rounds}")
    if not ns.seeds or not ns.starts or min(ns.seeds + ns.starts) < 1:
        raise ValueError(f"sizes must be >= 1, got --seeds {ns.seeds} --starts {ns.starts}")
    out = bench_ray_breakeven(ns.task, ns.seeds, ns.starts, ns.t_max, ns.rounds, ns.num_cpus)
    if ns.json:
        print(json.dumps(out, indent=1))
        return 0
    print(
        f"{ns.task} ({out['episode_steps']} steps), basin {out['basin_steps']} steps, "
        f"{ns.num_cpus} CPUs, {ns.rounds} rounds"
    )
    for name, unit in (("evaluate", "episode-steps"), ("basin", "start-steps")):
        sec = out[name]
        print(
            f"{name}: Ray start {sec['ray_start_s']} s, first Ray call {sec['first_call_s']} s, "
            f"warm {sec['warm_call_s']} s; "
            f"break-even {sec['break_even_running']} {unit} (Ray running), "
            f"{sec['break_even_with_start']} (with its start, {sec['start_cost_s']} s)"
        )
        for row in sec["rows"]:
            print("  " + ", ".join(f"{k}={v}" for k, v in row.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
