"""The evaluation harness over Ray tasks: the seeds split into chunks, one Ray task per chunk.

Each task runs :func:`formation_env.baselines.evaluate.compare` on its seeds, exactly as the
local run does for those seeds (an episode depends on its seed only, and the batched core
computes each swarm's row independently of the others), and the driver joins the per-episode
records in seed order and aggregates them once. So ``compare_ray`` returns the same records
and summaries as ``compare``, bit for bit (tested); only ``wall_time`` differs.

Policies travel to the workers as specs (``"robust"``, ``"ppo:PATH"``, ``"rllib:PATH"``) or
as picklable factories; a checkpoint path must be readable on every node of a cluster (a
shared file system, or the same path on each machine).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formation_env.baselines.evaluate import (
    EvaluationResult,
    compare,
    resolve_seeds,
    summarize,
)
from formation_env.ray_backend import init_ray, ray_map, split_evenly

__all__ = ["compare_ray", "merge_results"]


#: key of ``EvaluationResult.extra`` that names the Ray node a chunk ran on (removed on merge)
_NODE_KEY = "ray_node"


def _chunk(
    seeds: list[int], *, policies: list[Any], task: Any, options: dict[str, Any]
) -> dict[str, EvaluationResult]:
    """One Ray task: every policy on these seeds (module level, so Ray imports it); each
    result records the node it ran on, so that the driver can say how far the work spread."""
    from formation_env.ray_backend import import_ray

    node = import_ray().get_runtime_context().get_node_id()
    out = compare(policies, task, seeds, **options)
    for res in out.values():
        res.extra[_NODE_KEY] = node
    return out


def merge_results(parts: Sequence[EvaluationResult], confidence: float = 0.95) -> EvaluationResult:
    """One result from the results of consecutive seed chunks of the same policy and task.

    The records are joined in order and aggregated once, as :func:`summarize` does for a
    single run; the first episode's trajectory and shape come from the first chunk.

    Raises:
        ValueError: no parts, or parts of different policies or tasks.
    """
    if not parts:
        raise ValueError("no results to merge")
    first = parts[0]
    if any((p.policy, p.task) != (first.policy, first.task) for p in parts):
        raise ValueError("only results of one policy on one task can be merged")
    episodes = [e for p in parts for e in p.episodes]
    return EvaluationResult(
        policy=first.policy,
        task=first.task,
        env_kwargs=first.env_kwargs,
        seeds=[s for p in parts for s in p.seeds],
        episodes=episodes,
        summary=summarize(episodes, confidence),
        times=first.times,
        traces={k: np.concatenate([p.traces[k] for p in parts]) for k in first.traces},
        trajectory=first.trajectory,
        shape=first.shape,
        backend=first.backend,
        wall_time=sum(p.wall_time for p in parts),
        extra=dict(first.extra),
    )


def compare_ray(
    policies: Sequence[Any],
    task: str | Mapping[str, Any] = "star6",
    seeds: Sequence[int] | int | None = None,
    episodes: int | None = None,
    *,
    workers: int | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    **options: Any,
) -> dict[str, EvaluationResult]:
    """:func:`~formation_env.baselines.evaluate.compare` with the seeds split over Ray tasks.

    Args:
        policies: specs or picklable factories ``env -> policy``.
        task: a task name or env keyword arguments.
        seeds: the episode seeds, or the first seed.
        episodes: number of episodes when ``seeds`` is not a list.
        workers: number of Ray tasks (default: the CPUs of the Ray cluster).
        address: ``None`` (Ray on this machine) or a cluster address (``"auto"``).
        num_cpus: CPUs of an embedded Ray (default: all).
        **options: ``seed``, ``max_cycles``, ``backend`` (``auto``/``env``/``batch``,
            inside each task), ``label``, ``task_label``, ``confidence`` of ``evaluate``.

    Returns:
        ``{label: result}`` in the order given, equal to the local ``compare``'s; each
        result's ``extra`` says how many Ray tasks (``ray_tasks``) ran on how many nodes
        (``ray_nodes``).

    Raises:
        ValueError: no policy, bad seeds or workers, or what ``evaluate`` refuses.
        ImportError: Ray is not installed.
    """
    if not policies:
        raise ValueError("no policy to evaluate")
    options = dict(options)
    options.pop("progress", None)  # progress bars of remote tasks would interleave
    seed_list = resolve_seeds(seeds, episodes, options.pop("seed", 0))
    t0 = time.perf_counter()
    ray = init_ray(address, num_cpus)
    if workers is None:
        workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
    chunks = split_evenly(seed_list, workers)
    parts = ray_map(_chunk, chunks, policies=list(policies), task=task, options=options)
    confidence = options.get("confidence", 0.95)
    out: dict[str, EvaluationResult] = {}
    for label in parts[0]:
        nodes = {p[label].extra.pop(_NODE_KEY, None) for p in parts}
        merged = merge_results([p[label] for p in parts], confidence)
        merged.wall_time = time.perf_counter() - t0
        merged.extra["ray_tasks"] = len(chunks)
        merged.extra["ray_nodes"] = len(nodes - {None})
        out[label] = merged
    return out
