"""The success criterion of a formation task, defined once.

The environments' infos, the evaluation harness and the training callbacks all call these
functions, so "success" means one thing everywhere.

A swarm is **formed** at a sample when every robot is within the curve tolerance of the
curve and, on a task with a spacing, every link of the ring (:mod:`formation_env.task.
spacing`) is within the gap tolerance. An episode **succeeds** when the swarm was formed
at each of its last ``window`` samples and no two robots were ever closer than
``min_pair``.

=================  ====================  ====================  =========================
task               curve tolerance       gap tolerance         window
=================  ====================  ====================  =========================
v1, ``even``       0.05 unicycles,       every gap within      the last 5 s
                   0.02 points           10 % of P/N
v1, ``fixed``      0.05 / 0.02           the N − 1 links       the last 5 s
                                         within 0.04 / 0.02
                                         of d_des
v0 (no spacing)    0.05                  none                  the last sample
=================  ====================  ====================  =========================

and, for all, no two robots ever closer than 0.03 (:data:`MIN_PAIR_DISTANCE`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from formation_env.task.task_config import TaskConfig

__all__ = [
    "CHAIN_TOLERANCE",
    "CURVE_TOLERANCE",
    "MIN_PAIR_DISTANCE",
    "SUCCESS_WINDOW_SECONDS",
    "SuccessCriterion",
    "success_criterion",
    "formed",
    "robots_formed",
    "update_counters",
    "trailing_run",
    "episode_success",
]

#: no two robots may ever come closer than this (centre to centre)
MIN_PAIR_DISTANCE: float = 0.03
#: a v1 formation must hold for this long at the end of the episode
SUCCESS_WINDOW_SECONDS: float = 5.0
#: curve tolerance of a v1 task by dynamics (the paper's section 5 acceptance too)
CURVE_TOLERANCE: Mapping[str, float] = MappingProxyType({"unicycle": 0.05, "point": 0.02})
#: link tolerance of a fixed-spacing (chain) task by dynamics (the paper's spring
#: acceptance too)
CHAIN_TOLERANCE: Mapping[str, float] = MappingProxyType({"unicycle": 0.04, "point": 0.02})
#: gap tolerance of an even-spacing task, relative to P / N
_EVEN_RELATIVE_TOL = 0.1
#: curve tolerance of the v0 task (reach the curve), for both dynamics
_V0_CURVE_TOL = 0.05


@dataclass(frozen=True)
class SuccessCriterion:
    """The thresholds of one task's success.

    Attributes:
        curve_tolerance: largest allowed distance of a robot to the curve.
        spacing: ``"even"``, ``"fixed"`` or ``None`` (no spacing requirement, v0).
        gap_tolerance: largest allowed link error: absolute for ``"fixed"``, relative to
            the desired gap ``P / N`` for ``"even"``; unused without a spacing.
        window: number of consecutive final samples that must all be formed.
        min_pair: smallest allowed distance between two robots over the episode.
    """

    curve_tolerance: float
    spacing: str | None
    gap_tolerance: float
    window: int
    min_pair: float = MIN_PAIR_DISTANCE

    def gap_limit(self, desired_gap: ArrayLike) -> NDArray[np.float64]:
        """The absolute link tolerance of each swarm, ``(B,)``, from its desired gap."""
        want = np.atleast_1d(np.asarray(desired_gap, dtype=np.float64))
        if self.spacing == "even":
            return self.gap_tolerance * want
        return np.full(want.shape, self.gap_tolerance)


def success_criterion(config: TaskConfig) -> SuccessCriterion:
    """The success criterion of a task (see the module table)."""
    if config.spacing is None:
        return SuccessCriterion(_V0_CURVE_TOL, None, 0.0, 1)
    window = max(1, math.ceil(SUCCESS_WINDOW_SECONDS / config.dt - 1e-9))
    tol = _EVEN_RELATIVE_TOL if config.spacing == "even" else CHAIN_TOLERANCE[config.dynamics]
    return SuccessCriterion(CURVE_TOLERANCE[config.dynamics], config.spacing, tol, window)


_NO_GAPS = np.zeros((0, 0))
_NO_LIMITS = np.zeros(0)


def update_counters(
    criterion: SuccessCriterion,
    curve_dist: NDArray[np.float64],
    nearest: NDArray[np.float64],
    formed_run: NDArray[np.int64],
    min_pair: NDArray[np.float64],
    gap_error: NDArray[np.float64] | None = None,
    desired_gap: NDArray[np.float64] | None = None,
) -> None:
    """Advance the success bookkeeping of every swarm by one sample, in place.

    Args:
        criterion: the task's criterion.
        curve_dist: ``(B, N)`` distance of every robot to the curve.
        nearest: ``(B, N)`` each robot's nearest-neighbour distance (the closest
            approach of two robots is its minimum).
        formed_run: ``(B,)`` int64, consecutive formed samples so far (updated).
        min_pair: ``(B,)`` closest approach so far (updated).
        gap_error: ``(B, N)`` link errors (:func:`formation_env.task.spacing.gap_error`);
            needed with a spacing.
        desired_gap: ``(B,)`` the desired gap of each swarm; needed with a spacing.
    """
    if criterion.spacing is None:
        gaps, limit = _NO_GAPS, _NO_LIMITS
    elif gap_error is None or desired_gap is None:
        raise ValueError("a task with a spacing needs gap_error and desired_gap")
    else:
        gaps, limit = gap_error, criterion.gap_limit(desired_gap)
    from formation_env.task.success_count import count_rows  # compiled: imports numba

    # float64 arrays as the core holds them (strided views are fine: no copies)
    count_rows(curve_dist, nearest, gaps, limit, criterion.curve_tolerance, formed_run, min_pair)


def formed(
    criterion: SuccessCriterion,
    curve_dist: ArrayLike,
    gap_error: ArrayLike | None = None,
    desired_gap: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """Whether each swarm is formed, ``(B,)`` from ``(B, N)`` inputs: the per-sample test
    of :func:`update_counters` on its own.

    Args:
        criterion: the task's criterion.
        curve_dist: distance of every robot to the curve.
        gap_error: ``|gap ahead − desired|`` of every robot
            (:func:`formation_env.task.spacing.gap_error`); needed with a spacing.
        desired_gap: ``(B,)`` the desired gap of each swarm; needed with a spacing.
    """
    d = np.asarray(curve_dist, dtype=np.float64)
    run = np.zeros(d.shape[0], dtype=np.int64)
    e = None if gap_error is None else np.asarray(gap_error, dtype=np.float64)
    g = None if desired_gap is None else np.asarray(desired_gap, dtype=np.float64)
    update_counters(criterion, d, np.full(d.shape, np.inf), run, np.full(d.shape[0], np.inf),
                    e, g)  # fmt: skip
    return run == 1


def robots_formed(
    criterion: SuccessCriterion,
    curve_dist: ArrayLike,
    gap_error: ArrayLike | None = None,
    desired_gap: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """Whether each robot meets its share of the per-sample test, ``(B, N)``: within the
    curve tolerance and, with a spacing, its own link within the gap tolerance. A swarm
    is :func:`formed` exactly when all its robots are; this is the per-robot "in
    formation" of a task with a spacing (``FormationCore.in_formation``, the infos'
    ``fraction_in_formation``).

    Args: as :func:`formed`.
    """
    d = np.asarray(curve_dist, dtype=np.float64)
    ok = d <= criterion.curve_tolerance
    if criterion.spacing is None:
        return ok
    if gap_error is None or desired_gap is None:
        raise ValueError("a task with a spacing needs gap_error and desired_gap")
    limit = criterion.gap_limit(desired_gap)  # (B,)
    return ok & (np.asarray(gap_error, dtype=np.float64) <= limit[:, None])


def trailing_run(formed_trace: ArrayLike) -> NDArray[np.int64]:
    """Number of consecutive formed samples at the end of each trace, ``(B,)`` from
    ``(B, T)`` (the environments keep the same count step by step)."""
    f = np.asarray(formed_trace, dtype=bool)
    T = f.shape[-1]
    broken = ~f[..., ::-1]
    first = np.argmax(broken, axis=-1)  # index of the last unformed sample, from the end
    return np.where(broken.any(axis=-1), first, T).astype(np.int64)


def episode_success(
    criterion: SuccessCriterion, run: ArrayLike, min_pair: ArrayLike
) -> NDArray[np.bool_]:
    """Success of each episode, ``(B,)`` (a bool for scalar inputs).

    Args:
        criterion: the task's criterion.
        run: consecutive formed samples at the end (:func:`trailing_run`).
        min_pair: closest approach of two robots over the episode (``inf`` for N = 1).
    """
    if isinstance(run, (int, np.integer)) and isinstance(min_pair, (float, np.floating)):
        return bool(run >= criterion.window and min_pair >= criterion.min_pair)  # a scalar
    return (np.asarray(run) >= criterion.window) & (
        np.asarray(min_pair, dtype=np.float64) >= criterion.min_pair
    )
