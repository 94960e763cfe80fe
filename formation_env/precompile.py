"""Compile (or load from the cache) every kernel a typical run needs, ahead of time.

Why: with a cold numba cache the first env step compiles the fused kernel, about half a
minute on a small machine. ``formation_env.warmup()`` does it once, up front (e.g. after
installing, or in a container image build), so that later runs start in about a second.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["warmup"]


def warmup(*, parallel: bool = False, progress: bool = False) -> float:
    """Build and step small envs of both robot models; returns the seconds it took.

    Args:
        parallel: also compile the multi-threaded step used from 2,048 robots per batch
            on (about 20 s more when cold).
        progress: show a bar over the compile steps (on a terminal only, see
            :mod:`formation_env._progress`): a cold compile takes a minute or two, and a
            silent minute reads as a hang.

    The compiled code goes to numba's cache (see :mod:`formation_env._numba_cache`),
    so a second call, in this or a later process, takes about a second.
    """
    from formation_env._progress import progress_bar
    from formation_env.core.sim import FormationCore
    from formation_env.dynamics import point_step, unicycle_step
    from formation_env.neighbor_search import CELL_LIST_MIN_N
    from formation_env.neighbors import two_nearest
    from formation_env.safety import barrier_filter, barrier_params
    from formation_env.safety.barrier import PARALLEL_MIN_ROBOTS
    from formation_env.task.task_config import TaskConfig

    t0 = time.perf_counter()
    # (dynamics, swarms, robots, spacing): both robot models, and a task with a spacing
    # (the compiled formation pass), serial and with parallel threaded
    cases = [("unicycle", 1, 6, None), ("point", 1, 6, None), ("unicycle", 1, 6, "even")]
    if parallel:
        cases += [("unicycle", 512, 5, None), ("unicycle", 512, 5, "even")]
    with progress_bar(total=len(cases) + 2, desc="kernels", unit="step", enabled=progress) as bar:
        for dynamics, swarms, n, spacing in cases:
            bar.set_postfix_str(f"{dynamics} x {swarms * n}, spacing {spacing}", refresh=True)
            config = TaskConfig(dynamics=dynamics, n_robots=n, spacing=spacing)
            core = FormationCore(config, swarms)
            core.reset([np.random.default_rng(i) for i in range(swarms)])
            core.step(np.zeros((swarms, n, 2)))
            bar.update(1)
        # the array dynamics and both neighbour searches (reference path, analytic controller)
        bar.set_postfix_str("controller", refresh=True)
        unicycle_step(np.zeros((1, 3)), np.zeros((1, 2)))
        point_step(np.zeros((1, 2)), np.zeros((1, 2)))
        two_nearest(np.zeros((1, CELL_LIST_MIN_N, 2)), method="cells")
        bar.update(1)
        # the barrier safety filter (safety_filter="barrier"), serial and, with parallel,
        # the threaded pass of 2,048 robots and more
        bar.set_postfix_str("safety filter", refresh=True)
        params = barrier_params(TaskConfig(safety_filter="barrier"))
        for count in (1, PARALLEL_MIN_ROBOTS) if parallel else (1,):
            pose = np.zeros((count, 2, 3))
            pose[:, 1, 0] = 1.0
            barrier_filter(pose, np.zeros((count, 2, 2)), params)
        bar.update(1)
    return time.perf_counter() - t0
