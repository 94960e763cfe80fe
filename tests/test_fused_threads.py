"""The fused step gives the same bits on one thread and on several, and its FMA is exact.

Why: a robot's result must not depend on the batch it runs in (batched equals single). The
threaded step compiles the same per-robot code into another caller; with LLVM free to
fuse multiplies and adds (``fastmath={"contract"}``) it fused them differently there, and
about 5 % of the closest-point distances came out one ulp apart. The kernels now fuse
only where :func:`formation_env._fma.fma` says so.
"""

from __future__ import annotations

from fractions import Fraction

import numba
import numpy as np
import pytest

from formation_env._fma import fma
from formation_env.config import TaskConfig
from formation_env.core import FormationCore
from formation_env.core.fast import PARALLEL_MIN_ROBOTS
from formation_env.task.registry import get_task


@numba.njit
def _fma_kernel(a, b, c):
    return fma(a, b, c)


def test_fma_rounds_once() -> None:
    a = 1.0 + 2.0**-30
    b = 1.0 - 2.0**-30
    c = -1.0
    exact = Fraction(a) * Fraction(b) + Fraction(c)  # -2^-60, lost by a·b rounded first
    assert _fma_kernel(a, b, c) == float(exact) == -(2.0**-60)
    assert a * b + c == 0.0  # what two roundings give


def _distances(config: TaskConfig, num_swarms: int, threads: int) -> np.ndarray:
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        core = FormationCore(config, num_swarms)
        core.reset([np.random.default_rng(s) for s in range(num_swarms)])
        rng = np.random.default_rng(1)
        out = []
        for _ in range(4):
            step = core.step(rng.uniform(-1.2, 1.2, (num_swarms, config.n_robots, 2)))
            out.append(np.concatenate([core.curve_dist.ravel(), core.F.ravel(),
                                       step.reward.ravel(), core.gap_error.ravel(),
                                       core.swarm_means()[0].ravel()]))  # fmt: skip
        return np.array(out)
    finally:
        numba.set_num_threads(before)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
@pytest.mark.parametrize(
    ("config", "num_swarms"),
    [
        (TaskConfig(n_robots=6, shape="star"), 700),
        (TaskConfig(n_robots=50, dynamics="point"), 70),
        (TaskConfig.from_kwargs(**get_task("star6_v1").env_kwargs), 700),  # the pass, threaded
    ],
    ids=["star6-unicycle", "point50", "star6-v1"],
)
def test_threaded_step_equals_serial_bit_for_bit(config: TaskConfig, num_swarms: int) -> None:
    assert num_swarms * config.n_robots >= PARALLEL_MIN_ROBOTS  # the threaded kernel runs
    serial = _distances(config, num_swarms, 1)
    threaded = _distances(config, num_swarms, 2)
    assert np.array_equal(serial, threaded), int((serial != threaded).sum())
