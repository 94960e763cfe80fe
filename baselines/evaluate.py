"""The evaluation harness: every policy on the same task and the same seeds, same metrics.

:func:`evaluate` runs one policy for a list of seeds and returns an
:class:`EvaluationResult` with one record per episode and the aggregates with 95 %
confidence intervals; :func:`compare` does it for several policies on the same seeds.

Episode seed s means ``env.reset(seed=s)`` (the env's start positions and headings) and
``policy.reset(seed=s)`` (a random policy's own, independent stream): the same seed gives
identical records, and two policies evaluated on the same seeds start from the same
states.

Two backends, one simulator. ``"env"`` steps a PettingZoo ParallelEnv episode after
episode and exchanges per-agent dicts with :class:`~formation_env.baselines.policies.Policy.act`; it
works for every policy (PPO checkpoints included). ``"batch"`` runs all seeds at once in
the batched core that the env wraps (:class:`formation_env.core.FormationCore`, seeded
with the same per-episode Generators as ``env.reset(seed)``) and calls
:meth:`~formation_env.baselines.policies.BatchPolicy.act_batch` once per step for all episodes; it
gives the same records (tested), 6× faster at 10 seeds on 2 cores and more with more
seeds, and is chosen automatically
(``backend="auto"``) for policies that implement it when the task has a fixed shape.

The harness (unlike the policy) reads the simulator's ground truth after every step: the
poses and the geometric distances to the curve that the env computed with
``shape.closest`` (``env.core.pose``, ``env.core.curve_dist``).

Metrics of an episode (:func:`episode_metrics`):

================================  ==============================================================
``success``                       the task's success criterion
                                  (:mod:`formation_env.task.success`, the one the envs report):
                                  on a v1 task the swarm is formed (on the curve *and* spaced)
                                  over the last 5 s and no two robots ever came closer than
                                  0.03; on a v0 task every robot is within 0.05 of the curve at
                                  the end and no two robots ever came closer than 0.03
``time_to_formation``             the time from which the swarm stays formed (the criterion's
                                  per-sample test) until the end (``None`` if not formed at the
                                  end)
``spacing_error``                 v1 tasks: mean over time after formation of the robots' link
                                  error along the curve (:func:`formation_env.task.spacing.
                                  gap_error`, the quantity the criterion bounds)
``final_spacing_error``           the same at the end
``slot_error``                    v1 tasks: MPE2 ``simple_formation``'s metric at the end: the
                                  mean distance of the robots to N slots spaced by the desired
                                  gap along the curve, after a Hungarian assignment, minimised
                                  over the slots' phase
                                  (:func:`~formation_env.baselines.metrics_extra.slot_error`)
``final_mean_distance``,          mean / max geometric distance to the curve at the end
``final_max_distance``
``saturated_spring_error``        mean over time after formation of the robots' spring error:
                                  the mean over their (up to two) neighbour slots of
                                  ``min(|d − d_des|, R − d_des)``, so that a neighbour beyond the
                                  sensing radius R counts as R − d_des, not as 0 (as in the env's
                                  spring reward, :func:`formation_env.metrics.
                                  spring_error_saturated`); 0 for a single robot
``final_saturated_spring_error``  the same at the end of the episode
``fraction_in_formation``         at the end, the env's in-formation test
                                  (:func:`formation_env.metrics.in_formation`)
``min_pair_distance``             closest approach of two robots over the episode
``collisions``                    contacts of two bodies (distance < 2·radius), counted once
                                  each
                                  (:func:`~formation_env.baselines.metrics_extra.collision_events`)
``control_effort``                mean squared normalised action (minus the effort reward)
``saturated_fraction``            share of commands at an actuator limit
``mean_return``                   the per-robot return (sum of rewards), averaged over robots
``spacing_cv``                    coefficient of variation of the arc-length gaps between
                                  consecutive robots around the curve, at the end
================================  ==============================================================

These are the only metric keys of the package: every evaluation — :func:`evaluate` and the
command line's ``formation-env evaluate``, the SB3 recipe's periodic evaluation
(:class:`formation_env.training.callbacks.PeriodicEvalCallback`) and the RLlib recipe's
(:mod:`formation_env.training.rllib_ppo`) — runs these rollouts (:func:`evaluate_batch`
for a policy that acts on whole batches) and reports :func:`summarize` of these records:
``success_rate`` (the share of successful episodes), ``n_episodes``, ``n_formed``
(episodes with a time to formation) and the mean of every metric above, ``None`` values
left out; :func:`evaluate` adds the 95 % intervals ``<key>_ci_low`` / ``<key>_ci_high``.
The periodic evaluations' ``eval.csv`` rows hold :data:`SUMMARY_KEYS` (the means, no
intervals). Keys of the periodic evaluation before it ran through the harness, and their
counterparts: ``mean_reward`` (per robot-step) is ``mean_return`` / steps; ``spacing_error``
(the final link error) is ``final_spacing_error``; ``spring_error`` (at the end, over the
*sensed* neighbours only) is ``final_saturated_spring_error`` where every neighbour is
sensed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from formation_env import metrics
from formation_env.baselines import metrics_extra as mx
from formation_env.baselines.policies import BatchPolicy, Policy
from formation_env.baselines.specs import policy_factory, policy_label
from formation_env.baselines.tasks import make_env, resolve_task
from formation_env.config import TaskConfig
from formation_env.core.api import actions_from_batch
from formation_env.core.sim import FormationCore
from formation_env.neighbors import two_nearest
from formation_env.task.success import (
    MIN_PAIR_DISTANCE,
    episode_success,
    success_criterion,
    trailing_run,
)

__all__ = [
    "SUCCESS_DISTANCE",
    "SUCCESS_MIN_PAIR",
    "METRICS",
    "SUMMARY_KEYS",
    "EvaluationResult",
    "FlatActPolicy",
    "Rollout",
    "evaluate",
    "evaluate_batch",
    "compare",
    "episode_metrics",
    "rollout_batch",
    "summarize",
    "summary_means",
    "resolve_seeds",
]

#: success on a v0 task: every robot this close to the curve at the end of the episode
#: (:func:`formation_env.task.success.success_criterion` holds every task's thresholds)
SUCCESS_DISTANCE: float = success_criterion(TaskConfig()).curve_tolerance
#: success: no two robots ever closer than this
SUCCESS_MIN_PAIR: float = MIN_PAIR_DISTANCE
#: aggregated per-episode metrics (besides ``success``), in table order
METRICS: tuple[str, ...] = (
    "final_mean_distance",
    "final_max_distance",
    "time_to_formation",
    "spacing_error",
    "final_spacing_error",
    "slot_error",
    "saturated_spring_error",
    "final_saturated_spring_error",
    "fraction_in_formation",
    "min_pair_distance",
    "collisions",
    "control_effort",
    "saturated_fraction",
    "mean_return",
    "spacing_cv",
)
#: metrics of a task with a safety filter only: the share of robot-steps whose command it
#: changed, and the mean change over those steps (m/s of the projection point)
SAFETY_METRICS: tuple[str, ...] = ("safety_intervention_rate", "safety_correction")
#: the keys of a summary without its intervals, in the order of a periodic evaluation's
#: ``eval.csv`` row (:func:`summary_means`)
SUMMARY_KEYS: tuple[str, ...] = ("n_episodes", "success_rate", "n_formed", *METRICS)
#: natural ranges of the bounded metrics (their intervals are clipped to them)
_RANGES: dict[str, tuple[float, float]] = {
    "final_mean_distance": (0.0, math.inf),
    "final_max_distance": (0.0, math.inf),
    "time_to_formation": (0.0, math.inf),
    "spacing_error": (0.0, math.inf),
    "final_spacing_error": (0.0, math.inf),
    "slot_error": (0.0, math.inf),
    "saturated_spring_error": (0.0, math.inf),
    "final_saturated_spring_error": (0.0, math.inf),
    "fraction_in_formation": (0.0, 1.0),
    "safety_intervention_rate": (0.0, 1.0),
    "safety_correction": (0.0, math.inf),
    "min_pair_distance": (0.0, math.inf),
    "collisions": (0.0, math.inf),
    "control_effort": (0.0, 1.0),
    "saturated_fraction": (0.0, 1.0),
    "mean_return": (-math.inf, 0.0),
    "spacing_cv": (0.0, math.inf),
}
_BATCH_CHUNK = 64  # episodes per batched rollout (bounds the memory of the recordings)
_PAIR_BUDGET = 2_000_000  # elements of a (b·(T+1), N, N) pair array in the metrics

Backend = Literal["auto", "env", "batch"]


@dataclass
class Rollout:
    """Recordings of B episodes of one policy on one task (ground truth, float64).

    Attributes:
        seeds: the B episode seeds.
        times: ``(T + 1,)`` seconds.
        poses: ``(B, T + 1, N, 3)`` x, y, heading (0 for points).
        curve_dist: ``(B, T + 1, N)`` geometric distance to the curve (``shape.closest``).
        actions: ``(B, T, N, 2)`` normalised actions as applied (clipped to [−1, 1]).
        rewards: ``(B, T, N)`` per-robot rewards.
        shapes: the B episodes' shapes.
        formed: ``(B, T + 1)`` the success criterion's per-sample test, as the core
            computed it.
        gap_error: ``(B, T + 1, N)`` link errors along the curve (tasks with a spacing),
            else ``None``.
        safety_active: ``(B, T, N)`` whether the safety filter changed each command (a
            task with ``safety_filter``; ``actions`` are then the filtered ones), else
            ``None``.
        safety_correction: ``(B, T, N)`` by how much (m/s), else ``None``.
    """

    seeds: list[int]
    times: NDArray[np.float64]
    poses: NDArray[np.float64]
    curve_dist: NDArray[np.float64]
    actions: NDArray[np.float64]
    rewards: NDArray[np.float64]
    shapes: list[Any]
    formed: NDArray[np.bool_]
    gap_error: NDArray[np.float64] | None = None
    safety_active: NDArray[np.bool_] | None = None
    safety_correction: NDArray[np.float64] | None = None


@dataclass
class EvaluationResult:
    """What :func:`evaluate` returns.

    Attributes:
        policy: the policy's label.
        task: the task's label.
        env_kwargs: the env keyword arguments used.
        seeds: the episode seeds, in order.
        episodes: one record per episode (plain JSON-able dicts; ``None`` = undefined).
        summary: aggregates: ``success_rate`` and the mean of every metric of
            :data:`METRICS`, each with ``<key>_ci_low`` / ``<key>_ci_high`` (95 %),
            ``n_episodes``, and ``n_formed`` (episodes with a time to formation, over
            which ``time_to_formation``, ``spacing_error`` and ``saturated_spring_error`` are
            averaged).
        times: ``(T + 1,)`` seconds.
        traces: ``mean_distance`` and ``saturated_spring_error``, each ``(E, T + 1)``: the mean over
            robots at every sample of every episode (for the figures).
        trajectory: ``(T + 1, N, 3)`` poses of the first episode.
        shape: the first episode's shape.
        backend: ``"env"`` or ``"batch"``.
        wall_time: seconds spent.
    """

    policy: str
    task: str
    env_kwargs: dict[str, Any]
    seeds: list[int]
    episodes: list[dict[str, Any]]
    summary: dict[str, float]
    times: NDArray[np.float64]
    traces: dict[str, NDArray[np.float64]]
    trajectory: NDArray[np.float64]
    shape: Any
    backend: str
    wall_time: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: labels, env kwargs, seeds, summary and episode records."""
        return {
            "policy": self.policy,
            "task": self.task,
            "env_kwargs": _jsonable(self.env_kwargs),
            "seeds": list(self.seeds),
            "backend": self.backend,
            "wall_time_s": round(self.wall_time, 3),
            "summary": _jsonable(self.summary),
            "episodes": _jsonable(self.episodes),
        }


# ---------------------------------------------------------------------- metrics
def episode_metrics(
    rollout: Rollout, config: TaskConfig
) -> tuple[dict[str, NDArray], dict[str, NDArray[np.float64]]]:
    """Per-episode metrics of a rollout (see the module docstring), all ``(B,)``.

    Returns:
        ``(metrics, traces)``: the metric arrays, and the ``(B, T + 1)`` traces
        ``mean_distance`` and ``saturated_spring_error`` (mean over robots).
    """
    pos = rollout.poses[..., :2]  # (B, T+1, N, 2)
    dist = rollout.curve_dist  # (B, T+1, N)
    B, T1, N, _ = pos.shape
    # the pair-based metrics need (T+1, N, N) arrays per episode: a few episodes at a time
    step = max(1, _PAIR_BUDGET // (T1 * N * N))
    parts = [_pair_metrics(pos[b : b + step], config) for b in range(0, B, step)]
    se, min_pair, collisions, final_nb = (np.concatenate(p) for p in zip(*parts))
    criterion = success_criterion(config)
    k = mx.settle_index(rollout.formed)  # (B,)
    ttf = np.where(k >= 0, rollout.times[np.maximum(k, 0)], np.nan)
    success = episode_success(criterion, trailing_run(rollout.formed), min_pair)
    nan = np.full(B, np.nan)
    link_error, final_link_error, slots = nan, nan, nan
    if rollout.gap_error is not None:
        gap_trace = rollout.gap_error.mean(axis=-1)  # (B, T+1)
        link_error, final_link_error = mx.mean_from(gap_trace, k), gap_trace[:, -1]
        slots = mx.slot_error(rollout.shapes, pos[:, -1], config)
    final = dist[:, -1]  # (B, N)
    # the env's in-formation test at the end (curve and spring tolerances of the task)
    inf_ = metrics.in_formation(
        final,
        final_nb,
        N,
        config.d_des,
        config.curve_tolerance,
        config.spring_tolerance,
    )
    shape = rollout.shapes[0]
    same_shape = all(s is shape for s in rollout.shapes)
    if same_shape:
        spacing = mx.spacing_cv(shape, pos[:, -1])
    else:
        spacing = np.concatenate(
            [mx.spacing_cv(s, pos[b : b + 1, -1]) for b, s in enumerate(rollout.shapes)]
        )
    out = {
        "success": success,
        "formed": k >= 0,
        "final_mean_distance": final.mean(axis=1),
        "final_max_distance": final.max(axis=1),
        "time_to_formation": ttf,
        "spacing_error": link_error,
        "final_spacing_error": final_link_error,
        "slot_error": slots,
        "saturated_spring_error": mx.mean_from(se, k),
        "final_saturated_spring_error": se[:, -1],
        "fraction_in_formation": inf_.mean(axis=1),
        "min_pair_distance": min_pair,
        "collisions": collisions,
        "control_effort": mx.control_effort(rollout.actions),
        "saturated_fraction": mx.saturated_fraction(rollout.actions, config.dynamics),
        "mean_return": rollout.rewards.sum(axis=1).mean(axis=1),
        "spacing_cv": spacing,
        "steps": np.full(B, T1 - 1),
    }
    if rollout.safety_active is not None:
        hits = rollout.safety_active.reshape(B, -1)
        size = rollout.safety_correction.reshape(B, -1)
        count = hits.sum(axis=1)
        out["safety_intervention_rate"] = hits.mean(axis=1)
        out["safety_correction"] = np.where(
            count > 0, (size * hits).sum(axis=1) / np.maximum(count, 1), np.nan
        )
    traces = {"mean_distance": dist.mean(axis=-1), "saturated_spring_error": se}
    if rollout.gap_error is not None:
        traces["spacing_error"] = rollout.gap_error.mean(axis=-1)
    return out, traces


def _pair_metrics(
    pos: NDArray[np.float64], config: TaskConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Spring error ``(b, T+1)``, closest approach ``(b,)``, collisions ``(b,)`` and the final
    neighbour distances ``(b, N, 2)`` of positions ``(b, T+1, N, 2)``."""
    b, T1, N, _ = pos.shape
    flat = pos.reshape(b * T1, N, 2)
    nb = two_nearest(flat, config.sensing_radius)
    # per-slot min(|d − d_des|, R − d_des) over the existing neighbour slots (an unsensed
    # neighbour counts as R − d_des, as in the env's spring reward), mean over robots
    slot_err = metrics.spring_error_saturated(nb.dist, N, config.d_des, config.spring_saturation)
    n_slots = max(int(metrics.neighbor_exists(N).sum()), 1)
    se = (slot_err.sum(axis=-1) / n_slots).reshape(b, T1, N).mean(axis=-1)
    min_pair = metrics.min_pair_distance(flat).reshape(b, T1).min(axis=1)  # inf if N = 1
    collisions = mx.collision_events(pos, config.limits.radius)
    return se, min_pair, collisions, nb.dist.reshape(b, T1, N, 2)[:, -1]


def _records(seeds: Sequence[int], m: Mapping[str, NDArray]) -> list[dict[str, Any]]:
    """Plain-Python records; non-finite numbers become ``None`` (so records compare ==)."""
    recs = []
    for b, s in enumerate(seeds):
        r: dict[str, Any] = {"seed": int(s)}
        for k, v in m.items():
            x = v[b].item()
            if isinstance(x, float) and not math.isfinite(x):
                x = None
            r[k] = x
        recs.append(r)
    return recs


def summarize(episodes: Sequence[Mapping[str, Any]], confidence: float = 0.95) -> dict[str, float]:
    """Aggregate episode records: means with t intervals, the success rate with Wilson's.

    ``None`` values (undefined: no formation, a single robot's pair distance) are left
    out of that metric's mean; ``n_formed`` counts the episodes with a formation.

    Raises:
        ValueError: no episodes (there is nothing to aggregate).
    """
    n = len(episodes)
    if n == 0:
        raise ValueError("no episodes to summarize")
    wins = sum(bool(e["success"]) for e in episodes)
    lo, hi = mx.wilson_interval(wins, n, confidence) if n else (math.nan, math.nan)
    out: dict[str, float] = {
        "n_episodes": float(n),
        "success_rate": wins / n if n else math.nan,
        "success_rate_ci_low": lo,
        "success_rate_ci_high": hi,
        "n_formed": float(sum(bool(e["formed"]) for e in episodes)),
    }
    present = tuple(k for k in SAFETY_METRICS if k in episodes[0])
    for key in (*METRICS, *present):
        vals = [np.nan if e[key] is None else float(e[key]) for e in episodes]
        m, lo, hi, _ = mx.mean_ci(vals, confidence)
        if key in _RANGES:  # a t interval can leave a bounded metric's range
            lo, hi = (float(np.clip(v, *_RANGES[key])) for v in (lo, hi))
        out[key] = m
        out[f"{key}_ci_low"] = lo
        out[f"{key}_ci_high"] = hi
    return out


def summary_means(summary: Mapping[str, float]) -> dict[str, float]:
    """The means of a :func:`summarize` summary, without the intervals (:data:`SUMMARY_KEYS`).

    Why: a periodic evaluation logs one row per evaluation; the means keep the harness's
    keys and leave out the interval columns that would triple the row.
    """
    return {k: float(summary[k]) for k in SUMMARY_KEYS}


# ---------------------------------------------------------------------- rollouts
def _rollout_env(policy: Any, env: Any, seeds: Sequence[int], bar: Any) -> Rollout:
    """One ParallelEnv, one episode after another (any :class:`Policy`)."""
    config: TaskConfig = env.config
    keys = list(env.possible_agents)
    T, N = config.max_cycles, config.n_robots
    E = len(seeds)
    poses = np.zeros((E, T + 1, N, 3))
    dist = np.zeros((E, T + 1, N))
    actions = np.zeros((E, T, N, 2))
    rewards = np.zeros((E, T, N))
    formed = np.zeros((E, T + 1), dtype=bool)
    gaps = np.zeros((E, T + 1, N)) if config.spacing is not None else None
    filtered = config.safety_filter is not None
    safety = np.zeros((E, T, N), dtype=bool) if filtered else None
    correction = np.zeros((E, T, N)) if filtered else None
    shapes = []
    for e, seed in enumerate(seeds):
        obs, _ = env.reset(seed=int(seed))
        policy.reset(seed=int(seed))
        shapes.append(env.shape)
        core = env.core
        poses[e, 0] = core.pose[0]
        dist[e, 0] = core.curve_dist[0]
        formed[e, 0] = core.formed_run[0] > 0
        if gaps is not None:
            gaps[e, 0] = core.gap_error[0]
        t = 0
        while env.agents:
            act = policy.act(obs)
            obs, rew, _, _, _ = env.step(act)
            if filtered:  # the commands the robots moved with
                actions[e, t] = np.clip(core.safety_action[0], -1.0, 1.0)
                safety[e, t] = core.safety_active[0]
                correction[e, t] = core.safety_correction[0]
            else:
                actions[e, t] = np.clip(
                    np.array([act[k] for k in keys], dtype=np.float64), -1.0, 1.0
                )
            rewards[e, t] = [rew[k] for k in keys]
            poses[e, t + 1] = core.pose[0]
            dist[e, t + 1] = core.curve_dist[0]
            formed[e, t + 1] = core.formed_run[0] > 0
            if gaps is not None:
                gaps[e, t + 1] = core.gap_error[0]
            t += 1
        bar.update(1)
    times = np.arange(T + 1) * config.dt
    return Rollout(
        list(seeds), times, poses, dist, actions, rewards, shapes, formed, gaps, safety, correction
    )


def _rollout_batch(policy: Any, env: Any, seeds: Sequence[int], bar: Any) -> Rollout:
    """All seeds at once in the batched core (a :class:`BatchPolicy`, fixed shape)."""
    return rollout_batch(policy, env.config, seeds, bar)


def rollout_batch(
    policy: Any, config: TaskConfig, seeds: Sequence[int], bar: Any = None
) -> Rollout:
    """All seeds at once in the batched core: the harness's batched rollout.

    Swarm j is reset from ``gymnasium.utils.seeding.np_random(seeds[j])``, exactly what
    ``env.reset(seed=seeds[j])`` of the PettingZoo env does, so the episodes are those of
    the ``"env"`` backend (tested; to round-off where the swarms' shapes differ, a
    ``shape_sampler``), at one policy call per step for all seeds.

    Args:
        policy: a :class:`BatchPolicy` (``reset_batch`` / ``act_batch``); a policy that
            reads the env's shape needs a task with a fixed shape (:func:`evaluate` checks).
        config: the task; ``config.max_cycles`` steps per episode.
        seeds: one episode per seed, in batches of at most 64.
        bar: a progress bar (``update(k)``), or ``None``.
    """
    T, N = config.max_cycles, config.n_robots
    parts = []
    for start in range(0, len(seeds), _BATCH_CHUNK):
        chunk = [int(s) for s in seeds[start : start + _BATCH_CHUNK]]
        B = len(chunk)
        core = FormationCore(config, B)
        core.reset([seeding.np_random(s)[0] for s in chunk])  # = env.reset(seed=s)
        policy.reset_batch(chunk)
        poses = np.zeros((T + 1, B, N, 3))
        dist = np.zeros((T + 1, B, N))
        actions = np.zeros((T, B, N, 2))
        rewards = np.zeros((T, B, N))
        formed = np.zeros((T + 1, B), dtype=bool)
        gaps = np.zeros((T + 1, B, N))
        safety = np.zeros((T, B, N), dtype=bool)
        correction = np.zeros((T, B, N))
        poses[0], dist[0] = core.pose, core.curve_dist
        formed[0], gaps[0] = core.formed_run > 0, core.gap_error
        obs = core.obs
        for t in range(T):
            a = np.asarray(policy.act_batch(obs))  # (B, N, 2)
            arr = actions_from_batch(a.reshape(B, 2 * N), B, N)  # the env's validation
            res = core.step(arr)
            obs = res.obs
            if config.safety_filter is not None:  # the commands the robots moved with
                arr = core.safety_action
                safety[t], correction[t] = core.safety_active, core.safety_correction
            actions[t] = np.clip(arr, -1.0, 1.0)
            rewards[t] = res.reward
            poses[t + 1], dist[t + 1] = core.pose, core.curve_dist
            formed[t + 1], gaps[t + 1] = core.formed_run > 0, core.gap_error
        if bar is not None:
            bar.update(B)
        shapes = [core.shapes[b] for b in range(B)]
        parts.append((poses, dist, actions, rewards, formed, gaps, safety, correction, shapes))
    cat = [
        np.ascontiguousarray(np.concatenate([p[i] for p in parts], axis=1).swapaxes(0, 1))
        for i in range(8)
    ]  # batch-first, C order (reductions then sum in the same order as the env backend)
    shapes = [s for p in parts for s in p[8]]
    times = np.arange(T + 1) * config.dt
    gap_error = cat[5] if config.spacing is not None else None
    filtered = config.safety_filter is not None
    return Rollout(
        [int(s) for s in seeds], times, cat[0], cat[1], cat[2], cat[3], shapes, cat[4], gap_error,
        cat[6] if filtered else None, cat[7] if filtered else None,
    )  # fmt: skip


# ---------------------------------------------------------------------- public API
def resolve_seeds(
    seeds: Sequence[int] | int | None, episodes: int | None, seed: int = 0
) -> list[int]:
    """The episode seeds: an explicit list, or ``episodes`` seeds ``S, S+1, …``.

    Args:
        seeds: a list of seeds; or an int S, the first seed; or ``None`` (use ``seed``).
        episodes: the number of episodes when ``seeds`` is not a list (default 20).
        seed: first seed when ``seeds`` is ``None``.

    Raises:
        ValueError: no episodes, a negative or non-integer seed, or both a list and a
            different ``episodes``.
    """

    def _seed(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"seeds must be integers, got {value!r}")
        return int(value)

    if seeds is None or isinstance(seeds, (int, np.integer)):
        first = _seed(seed if seeds is None else seeds)
        n = 20 if episodes is None else episodes
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
        out = list(range(int(first), int(first) + int(n)))
    else:
        out = [_seed(s) for s in seeds]
        if not out:
            raise ValueError("seeds must not be empty")
        if episodes is not None and episodes != len(out):
            raise ValueError(f"{len(out)} seeds given but episodes = {episodes}")
        if len(set(out)) != len(out):
            raise ValueError("seeds must not repeat (an episode would be counted twice)")
    if any(s < 0 for s in out):
        raise ValueError(f"seeds must be >= 0, got {min(out)}")
    return out


def _as_factory(policy: Any) -> tuple[Callable[[Any], Any], str]:
    """``(env -> policy, label)`` from a spec, a factory or a policy instance."""
    if isinstance(policy, str):
        return policy_factory(policy), policy_label(policy)
    if isinstance(policy, Policy) and not isinstance(policy, type):  # an instance: as it is
        return (lambda env: policy), type(policy).__name__
    if callable(policy):
        return policy, getattr(policy, "__name__", type(policy).__name__)
    raise ValueError(
        "policy must be a spec string, a factory env -> policy or a Policy, "
        f"got {type(policy).__name__}"
    )


def evaluate(
    policy: Any,
    task: str | Mapping[str, Any] = "star6",
    seeds: Sequence[int] | int | None = None,
    episodes: int | None = None,
    *,
    seed: int = 0,
    max_cycles: int | None = None,
    backend: Backend = "auto",
    progress: bool = False,
    label: str | None = None,
    task_label: str | None = None,
    confidence: float = 0.95,
) -> EvaluationResult:
    """Evaluate one policy on one task for a list of seeds.

    Args:
        policy: a spec (``"analytic"``, ``"robust"``, ``"random"``, ``"zero"``,
            ``"ppo:PATH"``), a factory ``env -> Policy`` (called once with the ParallelEnv
            of the task), or a Policy instance (used as it is).
        task: a task name of :data:`formation_env.baselines.tasks.TASKS` or ``parallel_env`` kwargs.
        seeds: the episode seeds, or the first seed S (then seeds S … S+episodes−1).
        episodes: number of episodes when ``seeds`` is not a list (default 20).
        seed: the first seed when ``seeds`` is ``None``.
        max_cycles: episode length override (steps).
        backend: ``"env"`` (ParallelEnv, any policy), ``"batch"`` (batched core, needs a
            :class:`BatchPolicy` and a fixed shape) or ``"auto"``.
        progress: show a tqdm bar.
        label: display name of the policy (default: from the spec or factory).
        task_label: display name of the task (default: the task name, or ``custom``).
        confidence: level of the intervals.

    Returns:
        An :class:`EvaluationResult`.

    Raises:
        ValueError: an unknown policy or task, bad seeds or backend.
    """
    if backend not in ("auto", "env", "batch"):
        raise ValueError(f"unknown backend {backend!r}; use 'auto', 'env' or 'batch'")
    if not (isinstance(confidence, (int, float)) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    make_policy, default_label = _as_factory(policy)
    default_task, env_kwargs = resolve_task(task, max_cycles=max_cycles)
    task_label = task_label or default_task
    seed_list = resolve_seeds(seeds, episodes, seed)
    name = label or default_label
    t0 = time.perf_counter()
    env = make_env(env_kwargs)
    env.reset(seed=seed_list[0])  # the policy may read the episode's shape at construction
    config: TaskConfig = env.config
    pol = make_policy(env)
    bound = getattr(pol, "config", None)
    if isinstance(bound, TaskConfig) and bound.replace(max_cycles=config.max_cycles) != config:
        raise ValueError(
            "the policy was built for another task (its env config differs); "
            "pass a factory env -> policy instead of an instance"
        )
    batchable = isinstance(pol, BatchPolicy) and config.shape_sampler is None
    if backend == "batch" and not batchable:
        raise ValueError(
            "backend='batch' needs a policy with reset_batch/act_batch and a task with a fixed "
            "shape; use backend='env'"
        )
    use_batch = batchable and backend != "env"
    from formation_env._progress import progress_bar

    with progress_bar(
        total=len(seed_list),
        desc=f"{task_label} {name}",
        unit="ep",
        enabled=progress,
        leave=False,
    ) as bar:
        run = _rollout_batch if use_batch else _rollout_env
        rollout = run(pol, env, seed_list, bar)
    m, traces = episode_metrics(rollout, config)
    records = _records(seed_list, m)
    return EvaluationResult(
        policy=name,
        task=task_label,
        env_kwargs=env_kwargs,
        seeds=seed_list,
        episodes=records,
        summary=summarize(records, confidence),
        times=rollout.times,
        traces=traces,
        trajectory=rollout.poses[0],
        shape=rollout.shapes[0],
        backend="batch" if use_batch else "env",
        wall_time=time.perf_counter() - t0,
        extra={"dynamics": config.dynamics, "n_robots": config.n_robots, "dt": config.dt},
    )


class FlatActPolicy:
    """A :class:`BatchPolicy` around a stateless map of stacked per-robot observations.

    Why: a learner's evaluation holds its network as ``act((M, obs_dim)) -> (M, 2)`` over
    the M robots of all swarms, not as a policy object; this is the shape the batched
    rollout calls.

    Args:
        act: ``(M, obs_dim)`` raw observations -> ``(M, 2)`` actions (clipped to [−1, 1]
            by the env, as every action).
    """

    def __init__(self, act: Callable[[NDArray[np.float32]], NDArray[Any]]) -> None:
        self._act = act

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Stateless: nothing to reset."""

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(B, N, obs_dim) -> (B, N, 2)``."""
        B, N, D = obs.shape
        return np.asarray(self._act(obs.reshape(B * N, D))).reshape(B, N, 2)


def evaluate_batch(
    policy: Any,
    config: TaskConfig,
    seeds: Sequence[int],
    *,
    max_cycles: int | None = None,
    confidence: float = 0.95,
) -> dict[str, float]:
    """The summary of a batched policy on a task and seeds: :func:`rollout_batch`, then
    :func:`episode_metrics` and :func:`summarize`.

    For callers that hold a :class:`~formation_env.config.TaskConfig` and a policy
    rather than env keyword arguments and a factory (the training recipes' periodic
    evaluation); the numbers are those of :func:`evaluate` on the same task and seeds.

    Args:
        policy: a :class:`BatchPolicy`, or ``act((M, obs_dim)) -> (M, 2)`` (wrapped in
            :class:`FlatActPolicy`).
        config: the task.
        seeds: one episode per seed.
        max_cycles: episode length (default ``config.max_cycles``).
        confidence: level of the intervals.

    Returns:
        The summary (the keys of the module docstring, with intervals).

    Raises:
        ValueError: bad seeds or episode length.
    """
    if not isinstance(policy, BatchPolicy):
        policy = FlatActPolicy(policy)
    if max_cycles is not None:
        if int(max_cycles) < 1:
            raise ValueError(f"max_cycles must be >= 1, got {max_cycles!r}")
        config = config.replace(max_cycles=int(max_cycles))
    seed_list = resolve_seeds(list(seeds), None)
    rollout = rollout_batch(policy, config, seed_list)
    m, _ = episode_metrics(rollout, config)
    return summarize(_records(seed_list, m), confidence)


def compare(
    policies: Sequence[Any],
    task: str | Mapping[str, Any] = "star6",
    seeds: Sequence[int] | int | None = None,
    episodes: int | None = None,
    **kwargs: Any,
) -> dict[str, EvaluationResult]:
    """:func:`evaluate` every policy on the same task and the same seeds.

    Returns:
        ``{label: result}`` in the order given.
    """
    if not policies:
        raise ValueError("no policy to evaluate")
    seed_list = resolve_seeds(seeds, episodes, kwargs.pop("seed", 0))
    out: dict[str, EvaluationResult] = {}
    for p in policies:
        res = evaluate(p, task, seed_list, **kwargs)
        out[res.policy] = res
    return out


def _jsonable(x: Any) -> Any:
    """Plain JSON values: non-finite floats -> None, numpy -> Python, objects -> str."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.integer, np.bool_)):
        return x.item()
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    if x is None or isinstance(x, (bool, int, str)):
        return x
    return str(x)
