"""Controller + dynamics throughput: closed-loop steps per second for several (B, N).

One step is what an environment does per tick: two nearest neighbours
(:func:`formation_env.neighbors.two_nearest`), one :func:`formation_env.control.
controller_step` for every robot of every swarm, and one dynamics step. Robots start
uniformly in the arena (centre ± 3·size) of the 7-harmonic star, so both phases and the
phase switch are exercised. Run::

    python benchmarks/bench_control.py [--steps 50] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from formation_env.control import (
    ControllerParams,
    ControllerState,
    controller_step,
    init_controller_state,
)
from formation_env.dynamics import DEFAULT_DT, point_step, unicycle_step
from formation_env.neighbors import two_nearest
from formation_env.shapes import get_shape

__all__ = ["CASES", "bench", "main"]

CASES: tuple[tuple[int, int], ...] = ((1, 6), (1, 1000), (1, 10000), (1024, 6))


def bench(
    B: int, N: int, dynamics: str, steps: int, law: str = "paper", seed: int = 0
) -> dict[str, float | int | str]:
    """Time ``steps`` closed-loop steps for ``B`` swarms of ``N`` robots."""
    shape = get_shape("star")
    params = ControllerParams(phase1_law=law)
    rng = np.random.default_rng(seed)
    half = 3.0 * shape.size
    pos = shape.center + rng.uniform(-half, half, (B, N, 2))
    x = (
        pos
        if dynamics == "point"
        else np.concatenate([pos, rng.uniform(-np.pi, np.pi, (B, N, 1))], axis=-1)
    )
    state = init_controller_state(x, params, shape)
    dt = DEFAULT_DT

    def step(x: np.ndarray, state: ControllerState) -> tuple[np.ndarray, ControllerState]:
        nb = two_nearest(x[..., :2])
        state, u = controller_step(shape, params, state, x, nb.rel, nb.mask, dt, dynamics)
        if dynamics == "point":
            return point_step(x, u, dt, params.v_max), state
        return unicycle_step(x, u, dt, params.v_max, params.w_max), state

    for _ in range(3):  # warm-up (numba kernels, caches)
        x, state = step(x, state)
    t0 = time.perf_counter()
    for _ in range(steps):
        x, state = step(x, state)
    elapsed = time.perf_counter() - t0
    sps = steps / elapsed
    return {
        "B": B,
        "N": N,
        "dynamics": dynamics,
        "law": law,
        "steps_per_s": sps,
        "robot_steps_per_s": sps * B * N,
        "ms_per_step": 1e3 * elapsed / steps,
    }


def main(argv: list[str] | None = None) -> int:
    """Run every case for both robot models and print a table (or JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=50, help="timed steps per case")
    ap.add_argument("--law", choices=("paper", "robust"), default="paper")
    ap.add_argument("--json", action="store_true", help="print JSON records")
    args = ap.parse_args(argv)
    rows = []
    for dynamics in ("point", "unicycle"):
        for B, N in CASES:
            steps = max(5, args.steps // 5) if B * N >= 5000 else args.steps
            rows.append(bench(B, N, dynamics, steps, args.law))
    if args.json:
        json.dump(rows, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print("| dynamics | B | N | steps/s | robot-steps/s | ms/step |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['dynamics']} | {r['B']} | {r['N']} | {r['steps_per_s']:.1f} | "
            f"{r['robot_steps_per_s']:.3g} | {r['ms_per_step']:.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
