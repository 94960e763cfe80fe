"""The basin study over Ray tasks: the starts split into chunks, one Ray task per chunk.

Why it gives the local numbers bit for bit: the driver draws every start with the same
Generator as :func:`formation_env.baselines.basin.basin_study` would, and each start is its
own swarm (one point robot, no neighbours), so a chunk computes exactly what the whole batch
computes for its rows. The one coupling is the early stop (the whole batch stops once *every* start
has arrived, and the robust law's fallback flag of an arrived robot may still change until
then): chunks that stopped before the slowest one are run again up to that step
(``min_steps``), which is rare, because a chunk with one failing start runs to ``t_max``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env.baselines.basin import BasinResult, basin_study, sample_starts
from formation_env.ray_backend import init_ray, ray_map, split_evenly

__all__ = ["basin_study_ray"]


def _chunk(
    xy: NDArray[np.float64], *, shape: Any, law: str, options: dict[str, Any]
) -> BasinResult:
    """One Ray task: the study on the given starts (module level, so Ray imports it)."""
    return basin_study(shape, law, xy, **options)


def basin_study_ray(
    shape: Any,
    law: str = "paper",
    starts: int | NDArray[np.float64] = 2000,
    rng: np.random.Generator | None = None,
    *,
    workers: int | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    **options: Any,
) -> BasinResult:
    """:func:`formation_env.baselines.basin.basin_study` with the starts split over Ray tasks.

    Args:
        shape: the formation shape.
        law: ``"paper"`` or ``"robust"``.
        starts: number of random starts (drawn here, with ``rng``) or the starts ``(S, 2)``.
        rng: generator of the random starts (required when ``starts`` is a number).
        workers: number of Ray tasks (default: the CPUs of the Ray cluster).
        address: ``None`` (Ray on this machine) or a cluster address (``"auto"``).
        num_cpus: CPUs of an embedded Ray (default: all).
        **options: ``t_max``, ``tol``, ``dt``, ``params``, ``seed`` of ``basin_study``.

    Returns:
        The same :class:`~formation_env.baselines.basin.BasinResult` as the local study.

    Raises:
        ValueError: a bad number of workers, or what ``basin_study`` refuses.
        ImportError: Ray is not installed.
    """
    if "min_steps" in options or "progress" in options:
        raise ValueError("min_steps and progress are set per chunk by the Ray backend")
    if isinstance(starts, int | np.integer):
        if rng is None:
            raise ValueError("a number of starts needs an rng (numpy.random.Generator)")
        xy = sample_starts(shape, int(starts), rng)
    else:
        xy = np.asarray(starts, dtype=np.float64)
    ray = init_ray(address, num_cpus)
    if workers is None:
        workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
    bounds = split_evenly(range(xy.shape[0]), workers)
    chunks = [xy[b[0] : b[-1] + 1] for b in bounds]
    common = {"shape": shape, "law": law}
    parts = ray_map(_chunk, chunks, options=options, **common)
    longest = max(p.steps for p in parts)
    redo = [i for i, p in enumerate(parts) if p.steps < longest]
    if redo:  # stopped early: run on to the step at which the whole batch stops
        again = ray_map(
            _chunk, [chunks[i] for i in redo], options={**options, "min_steps": longest}, **common
        )
        for i, p in zip(redo, again):
            parts[i] = p
    first = parts[0]
    return BasinResult(
        shape_name=first.shape_name,
        law=first.law,
        starts=np.concatenate([p.starts for p in parts]),
        success=np.concatenate([p.success for p in parts]),
        reach_time=np.concatenate([p.reach_time for p in parts]),
        fallback=np.concatenate([p.fallback for p in parts]),
        tol=first.tol,
        t_max=first.t_max,
        seed=first.seed,
        steps=longest,
    )
