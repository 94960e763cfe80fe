"""The barrier safety filter: its cost inside the step, and beside the Robotarium's QP.

Run: ``python -m benchmarks.bench_safety`` (``--quick`` for a short run, ``--json`` for
machine-readable output; ``--skip-rps`` without the Robotarium simulator).

Cases
    1. **Cost in the step.** The vector env with and without ``safety_filter="barrier"``,
       random actions, at (B, N) = (4096, 6) and one swarm of N = 10,000, timed in
       alternating rounds in this process (plain, filtered, plain, ...), process time.
       The figure is the per-round ratio filtered / plain: median, min and max.
    2. **Against the Robotarium's central QP** (``rps.utilities.barrier_certificates.
       create_unicycle_barrier_certificate_with_boundary``, cvxopt; ``pip install
       formation_env[robotarium]``). N ∈ {10, 30, 50} unicycles with the Robotarium's
       limits (0.2 m/s, dt = 0.033 s, projection 0.05 m) drive from random starts to
       random goals (paths cross), in a square arena that grows as √N. Both
       filters get the same nominal command (a go-to-point law on the projection point)
       and step the same exact unicycle dynamics; ours with a safety distance of 0.12 m
       between axles, rps with its ``safety_radius = 0.12`` (its projection points
       ``0.12 + 0.05`` apart). Reported: the closest pair of axles, the mean deviation
       ``‖u − u_nom‖`` of the projection point's velocity over robot-steps, the share of
       robots at their goal at the end, and the process time per filter call.
    3. **Ours alone at scale**: N = 1,000 and 10,000 robots on a 0.3 m grid trading
       places at random (the arena grows with N), time per call and the closest pair.

Peers are optional: without ``rps`` case 2 is skipped with a note. No peer code is
copied here.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

from benchmarks.bench_envs import _large_kwargs, _ours_vector
from formation_env.robotarium import ROBOTARIUM

__all__ = [
    "closest_pair_traces",
    "cost_in_step",
    "crossing",
    "format_table",
    "main",
    "plot_closest_pair",
    "run_benchmark",
]

#: the Robotarium's numbers (rps/robotarium_abc.py, cited in formation_env.robotarium)
RPS_DT = ROBOTARIUM.time_step
RPS_V_MAX = ROBOTARIUM.max_linear_velocity
RPS_W_MAX = ROBOTARIUM.max_angular_velocity
#: rps's defaults of create_unicycle_barrier_certificate_with_boundary
RPS_PROJECTION = 0.05
RPS_SAFETY_RADIUS = ROBOTARIUM.barrier_safety_radius


def _cpu_per_step(fn: Any, steps: int) -> float:
    t0 = time.process_time()
    for _ in range(steps):
        fn()
    return (time.process_time() - t0) / steps


def cost_in_step(num_envs: int, n_robots: int, rounds: int, steps: int) -> dict[str, Any]:
    """Per-round ratios of the filtered to the plain vector-env step (process time)."""
    kw = _large_kwargs(n_robots)
    sides = {
        "plain": _ours_vector(num_envs, n_robots, **kw),
        "barrier": _ours_vector(num_envs, n_robots, safety_filter="barrier", **kw),
    }
    for fn in sides.values():  # compilation, first allocations
        for _ in range(3):
            fn()
    times: dict[str, list[float]] = {k: [] for k in sides}
    for _ in range(rounds):
        for name, fn in sides.items():
            times[name].append(_cpu_per_step(fn, steps))
    ratios = np.array(times["barrier"]) / np.array(times["plain"])
    return {
        "num_envs": num_envs,
        "n_robots": n_robots,
        "plain_ms": 1e3 * float(np.median(times["plain"])),
        "barrier_ms": 1e3 * float(np.median(times["barrier"])),
        "ratio_median": float(np.median(ratios)),
        "ratio_min": float(ratios.min()),
        "ratio_max": float(ratios.max()),
        "rounds": rounds,
    }


def _spread(rng: np.random.Generator, n: int, half: float, gap: float) -> np.ndarray:
    """n points in ``[−half, half]²`` at least ``gap`` apart (rejection sampling)."""
    pts = np.empty((0, 2))
    while len(pts) < n:
        p = rng.uniform(-half, half, (4 * n, 2))
        for q in p:
            if len(pts) == n:
                break
            if len(pts) == 0 or np.min(np.linalg.norm(pts - q, axis=-1)) >= gap:
                pts = np.vstack([pts, q])
    return pts


def _start(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
    """Poses (N, 3) and goals (N, 2) of the crossing scenario, and the arena half size.

    Up to 50 robots: random starts and goals at least 0.3 m apart (wider than either
    filter's radius between projection points) in an arena that grows as sqrt(N), every
    robot facing its goal. More: a grid at 0.3 m whose robots trade places at random
    (paths cross in every direction).
    """
    rng = np.random.default_rng(seed)
    if n <= 50:
        half = 0.6 + 0.2 * math.sqrt(n)
        xy = _spread(rng, n, half - 0.3, 0.3)
        goal = _spread(rng, n, half - 0.3, 0.3)
    else:
        side = math.ceil(math.sqrt(n))
        g = (np.arange(side) - (side - 1) / 2) * 0.3
        xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)[:n]
        goal = xy[rng.permutation(n)]
        half = float(np.abs(g).max()) + 0.5
    heading = np.arctan2(goal[:, 1] - xy[:, 1], goal[:, 0] - xy[:, 0])
    return np.concatenate([xy, heading[:, None]], axis=-1), goal, half


def _nominal(pose: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(N, 2) unicycle commands (v, w): the projection point driven to its goal at up to
    the speed limit (the Robotarium's single-integrator-to-unicycle map)."""
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    ahead = pose[:, :2] + RPS_PROJECTION * np.stack([c, s], axis=-1)
    u = 1.0 * (goal - ahead)
    norm = np.linalg.norm(u, axis=-1, keepdims=True)
    u = u * np.minimum(1.0, RPS_V_MAX / np.maximum(norm, 1e-12))
    v = c * u[:, 0] + s * u[:, 1]
    w = (-s * u[:, 0] + c * u[:, 1]) / RPS_PROJECTION
    return np.stack([np.clip(v, -RPS_V_MAX, RPS_V_MAX), np.clip(w, -RPS_W_MAX, RPS_W_MAX)], -1)


def _deviation(pose: np.ndarray, nominal: np.ndarray, safe: np.ndarray) -> np.ndarray:
    dv = safe[:, 0] - nominal[:, 0]
    dw = RPS_PROJECTION * (safe[:, 1] - nominal[:, 1])
    return np.sqrt(dv * dv + dw * dw)


def _closest(pose: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(pose[:, :2]).query(pose[:, :2], k=2)
    return float(d[:, 1].min())


def crossing(n: int, steps: int, which: str) -> dict[str, Any]:
    """Run the crossing scenario with one filter (``"ours"`` or ``"rps"``)."""
    from formation_env.dynamics import unicycle_step
    from formation_env.safety import BarrierParams, barrier_filter, interaction_radius

    pose, goal, half = _start(n)
    if which == "ours":
        params = BarrierParams(
            safety_distance=RPS_SAFETY_RADIUS, gain=0.5, projection_distance=RPS_PROJECTION,
            dt=RPS_DT, v_max=RPS_V_MAX, w_max=RPS_W_MAX, arena_half_size=half, unicycle=True,
            reach=interaction_radius(RPS_SAFETY_RADIUS, RPS_PROJECTION, RPS_DT, RPS_V_MAX,
                                     RPS_W_MAX),
        )  # fmt: skip
        scale = np.array([RPS_V_MAX, RPS_W_MAX])

        def safe_command(p: np.ndarray, nom: np.ndarray) -> np.ndarray:
            out = barrier_filter(p[None], (nom / scale)[None], params)
            return out.action[0] * scale

    else:
        from cvxopt import solvers
        from rps.utilities.barrier_certificates import (
            create_unicycle_barrier_certificate_with_boundary,
        )

        solvers.options["show_progress"] = False
        cert = create_unicycle_barrier_certificate_with_boundary(
            safety_radius=RPS_SAFETY_RADIUS, projection_distance=RPS_PROJECTION,
            magnitude_limit=RPS_V_MAX, boundary_points=np.array([-half, half, -half, half]),
        )  # fmt: skip

        def safe_command(p: np.ndarray, nom: np.ndarray) -> np.ndarray:
            return np.asarray(cert(np.ascontiguousarray(nom.T), np.ascontiguousarray(p.T))).T

    safe_command(pose, _nominal(pose, goal))  # compile / warm up
    closest = _closest(pose)
    deviation = 0.0
    cpu = 0.0
    for _ in range(steps):
        nom = _nominal(pose, goal)
        t0 = time.process_time()
        safe = safe_command(pose, nom)
        cpu += time.process_time() - t0
        deviation += float(_deviation(pose, nom, safe).mean())
        pose = unicycle_step(pose[None], safe[None], RPS_DT, RPS_V_MAX, RPS_W_MAX)[0]
        pose[:, :2] = np.clip(pose[:, :2], -half, half)
        closest = min(closest, _closest(pose))
    at_goal = np.linalg.norm(pose[:, :2] - goal, axis=-1) < 0.1
    return {
        "n_robots": n,
        "filter": which,
        "closest_pair": closest,
        "mean_deviation": deviation / steps,
        "at_goal": float(at_goal.mean()),
        "ms_per_call": 1e3 * cpu / steps,
        "steps": steps,
    }


def closest_pair_traces(n_robots: int = 48, steps: int = 400, seed: int = 0) -> dict[str, Any]:
    """The closest pair over time under random actions, filter off and on: the same swarm
    (Star6-v2 with n_robots in a 2 × 2 m spawn box), the same seed and actions."""
    import formation_env

    traces: dict[str, Any] = {}
    for safety in (None, "barrier"):
        env = formation_env.parallel_env(
            task="Star6-v2", n_robots=n_robots, spawn_low=(-1.0, -1.0), spawn_high=(1.0, 1.0),
            max_cycles=steps, safety_filter=safety,
        )  # fmt: skip
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        closest = []
        while env.agents:
            act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
            env.step(act)
            closest.append(_closest(env.core.pose[0]))
        traces["barrier" if safety else "off"] = closest
    traces["dt"] = 0.05
    traces["safety_distance"] = 0.05
    return traces


def plot_closest_pair(traces: dict[str, Any], path: str) -> None:
    """The figure of :func:`closest_pair_traces` (matplotlib, written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from formation_env._atomic import atomic_path

    t = np.arange(1, len(traces["off"]) + 1) * traces["dt"]
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    ax.plot(t, traces["off"], label="no filter", color="C3")
    ax.plot(t, traces["barrier"], label='safety_filter="barrier"', color="C0")
    ax.axhline(traces["safety_distance"], color="k", ls="--", lw=0.8, label="safety distance")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("closest pair (m)")
    ax.set_yscale("log")
    ax.set_title("48 unicycles, random actions: the closest pair of robots")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def _have_rps() -> bool:
    try:
        import cvxopt  # noqa: F401
        import rps.utilities.barrier_certificates  # noqa: F401
    except Exception:  # any import failure means "skip this peer"
        return False
    return True


def run_benchmark(quick: bool = False, skip_rps: bool = False) -> dict[str, Any]:
    """Every case; the figures as a dict (see the module docstring)."""
    rounds = 3 if quick else 7
    res: dict[str, Any] = {
        "cost": [
            cost_in_step(4096, 6, rounds, 5 if quick else 20),
            cost_in_step(1, 10_000, rounds, 5 if quick else 20),
        ],
        "crossing": [],
    }
    steps = 200 if quick else 600
    if skip_rps or not _have_rps():
        res["note"] = "rps / cvxopt not installed: the Robotarium comparison was skipped"
        peers: tuple[str, ...] = ("ours",)
    else:
        peers = ("ours", "rps")
    for n in (10, 30, 50):
        for which in peers:
            res["crossing"].append(crossing(n, steps, which))
    for n in (1000, 10_000):
        res["crossing"].append(crossing(n, 20 if quick else 60, "ours"))
    return res


def format_table(res: dict[str, Any]) -> str:
    """Two tables that fit a terminal."""
    lines = ["filter cost in the vector-env step (process time, filtered / plain per round)"]
    lines.append(f"{'B x N':>12}  {'plain ms':>9}  {'filtered ms':>11}  {'ratio (min-max)':>20}")
    for c in res["cost"]:
        span = f"{c['ratio_median']:.2f} ({c['ratio_min']:.2f}-{c['ratio_max']:.2f})"
        lines.append(
            f"{c['num_envs']:>5} x {c['n_robots']:<6}  {c['plain_ms']:>9.2f}  "
            f"{c['barrier_ms']:>11.2f}  {span:>20}"
        )
    lines += ["", "crossing scenario (Robotarium limits; ours: D = 0.12 m between axles)"]
    lines.append(
        f"{'N':>6}  {'filter':>6}  {'closest':>8}  {'deviation':>9}  {'at goal':>7}  {'ms/call':>8}"
    )
    for c in res["crossing"]:
        lines.append(
            f"{c['n_robots']:>6}  {c['filter']:>6}  {c['closest_pair']:>8.4f}  "
            f"{c['mean_deviation']:>9.4f}  {c['at_goal']:>7.2f}  {c['ms_per_call']:>8.3f}"
        )
    if "note" in res:
        lines += ["", res["note"]]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds and steps")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--skip-rps", action="store_true", help="without the Robotarium QP")
    parser.add_argument("--plot", metavar="PNG", help="only write the closest-pair figure here")
    args = parser.parse_args(argv)
    if args.plot:
        plot_closest_pair(closest_pair_traces(), args.plot)
        print(f"wrote {args.plot}")
        return 0
    res = run_benchmark(quick=args.quick, skip_rps=args.skip_rps)
    print(json.dumps(res, indent=2) if args.json else format_table(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
