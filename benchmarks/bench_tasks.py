"""Whole-episode throughput of RandomShape-v0 against Star6-v0, and contour loading.

Run: ``python -m benchmarks.bench_tasks``. The env figures are env-steps/s over whole
episodes (resets included) of the Gymnasium envs with random actions, after one untimed
episode each; RandomShape's pool (shapes and closest-point grids) is built first, and its
one-time cost is reported apart.
Contour loading times the self-intersection test and a full ``Shape.from_points`` of a
traced-looking contour of 10⁵ points.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium as gym
import numpy as np

import formation_env  # noqa: F401 - registers the ids
from formation_env.config import TaskConfig
from formation_env.core.closest import curve_table, run_grid
from formation_env.shapes import Shape
from formation_env.shapes.pool import default_pool
from formation_env.shapes.validation import polygon_self_intersects

__all__ = ["main", "run_benchmark"]


def _episodes_per_second(env_id: str, episodes: int, seed: int = 0) -> float:
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    acts = rng.uniform(-1, 1, (64,) + env.action_space.shape).astype(np.float32)

    def episode(s: int) -> int:
        env.reset(seed=s)
        steps, done = 0, False
        while not done:
            _, _, term, trunc, _ = env.step(acts[steps % 64])
            steps += 1
            done = term or trunc
        return steps

    episode(10**6)  # untimed: compilation, first shape
    t0 = time.perf_counter()
    steps = sum(episode(seed + e) for e in range(episodes))
    return steps / (time.perf_counter() - t0)


def _contour(n: int) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    r = 1.0 + 0.15 * np.cos(5 * t) + 0.05 * np.sin(11 * t)
    return np.c_[r * np.cos(t), r * np.sin(t)]


def run_benchmark(episodes: int = 40, contour_points: int = 100_000) -> dict[str, Any]:
    """Measure and return the figures as a dict."""
    t0 = time.perf_counter()
    for shape in default_pool().build_all():  # the shapes and their closest-point grids
        curve_table(shape)
        run_grid(shape, TaskConfig().arena_half_size)
    pool_build = time.perf_counter() - t0
    star = _episodes_per_second("formation_env/Star6-v0", episodes)
    rand = _episodes_per_second("formation_env/RandomShape-v0", episodes)
    pts = _contour(contour_points)
    t0 = time.perf_counter()
    polygon_self_intersects(pts)
    t_si = time.perf_counter() - t0
    t0 = time.perf_counter()
    Shape.from_points(pts, 7)
    t_fit = time.perf_counter() - t0
    return {
        "episodes": episodes,
        "star6_env_steps_per_s": star,
        "random_shape_env_steps_per_s": rand,
        "ratio": star / rand,
        "pool_shapes": len(default_pool()),
        "pool_build_s": pool_build,
        "contour_points": contour_points,
        "self_intersection_s": t_si,
        "from_points_s": t_fit,
    }


def main(argv: list[str] | None = None) -> int:
    """Print the figures (or JSON)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40, help="timed episodes per env")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    r = run_benchmark(args.episodes)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"Star6-v0        {r['star6_env_steps_per_s']:10,.0f} env-steps/s (whole episodes)")
    print(f"RandomShape-v0  {r['random_shape_env_steps_per_s']:10,.0f} env-steps/s "
          f"(Star6/RandomShape = {r['ratio']:.2f}; pool of {r['pool_shapes']} built once in "
          f"{r['pool_build_s']:.1f} s)")  # fmt: skip
    print(
        f"contour of {r['contour_points']:,} points: self-intersection test "
        f"{r['self_intersection_s']:.2f} s, Shape.from_points {r['from_points_s']:.2f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
