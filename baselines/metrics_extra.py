"""Episode metrics that :mod:`formation_env.metrics` does not have (yet), and CI statistics.

:mod:`formation_env.metrics` measures one instant of B swarms, ``(B, N, ·)``. The
evaluation also needs quantities of a whole episode — when the formation was reached,
how many collisions happened, how hard the actuators worked — and the confidence
intervals of the aggregates. They are pure, batch-first functions here: time series are
``(B, T, N, ·)`` (B episodes, T samples, N robots), and every function calls the
instantaneous metrics of :mod:`formation_env.metrics` instead of re-deriving them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env import metrics

__all__ = [
    "settle_index",
    "mean_from",
    "collision_events",
    "arc_length",
    "spacing_cv",
    "slot_error",
    "saturated_fraction",
    "control_effort",
    "mean_ci",
    "wilson_interval",
]


def settle_index(ok: ArrayLike) -> NDArray[np.int64]:
    """First sample from which a condition holds until the end, ``(B,)`` (−1 if it fails
    at the end).

    Args:
        ok: ``(B, T)`` bool, e.g. "every robot is within 0.05 of the curve".

    Returns:
        ``k`` with ``ok[b, k:]`` all True and ``ok[b, k−1]`` False (0 if always true),
        or −1 where ``ok[b, −1]`` is False: the swarm was not in formation at the end.
    """
    ok = np.asarray(ok, dtype=bool)
    if ok.ndim != 2 or ok.shape[1] == 0:
        raise ValueError(f"ok must be (B, T) with T >= 1, got {ok.shape}")
    T = ok.shape[1]
    bad = ~ok
    # index of the last False sample (T-1 - position of the first False in the reversed row)
    any_bad = bad.any(axis=1)
    last_bad = T - 1 - np.argmax(bad[:, ::-1], axis=1)
    k = np.where(any_bad, last_bad + 1, 0)
    return np.where(ok[:, -1], k, -1).astype(np.int64)


def mean_from(series: ArrayLike, start: ArrayLike) -> NDArray[np.float64]:
    """Mean of ``series[b, start[b]:]`` per row, ``(B,)``; NaN where ``start < 0``.

    Args:
        series: ``(B, T)``.
        start: ``(B,)`` first sample to include (from :func:`settle_index`).
    """
    x = np.asarray(series, dtype=np.float64)
    k = np.asarray(start, dtype=np.int64)
    T = x.shape[1]
    keep = np.arange(T)[None, :] >= np.where(k < 0, T, k)[:, None]  # (B, T)
    count = keep.sum(axis=1)
    total = np.where(keep, x, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def collision_events(pos: ArrayLike, radius: float) -> NDArray[np.int64]:
    """Number of collisions per episode, ``(B,)``: a pair of robots that comes into body
    contact (distance < 2·radius) counts once per contact, however long it lasts.

    Counting contact *onsets* rather than contact samples makes the number independent
    of the control period and of how long two robots stay pressed together. A contact at
    the first sample counts as one.

    Args:
        pos: ``(B, T, N, 2)`` positions.
        radius: robot body radius.
    """
    p = np.asarray(pos, dtype=np.float64)
    B, T, N, _ = p.shape
    if N < 2:
        return np.zeros(B, dtype=np.int64)
    d = metrics.pairwise_distances(p.reshape(B * T, N, 2)).reshape(B, T, N, N)
    iu = np.triu_indices(N, k=1)
    touch = d[:, :, iu[0], iu[1]] < 2.0 * radius  # (B, T, P)
    onset = touch.copy()
    onset[:, 1:] &= ~touch[:, :-1]
    return onset.sum(axis=(1, 2)).astype(np.int64)


def _arc_table(shape: Any, samples: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(θ grid (samples + 1,), cumulative arc length there)`` by the trapezoid rule."""
    grid = np.linspace(0.0, 2.0 * np.pi, samples + 1)
    speed = np.linalg.norm(shape.efd_derivative(grid, 1), axis=-1)  # (samples + 1,)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(grid))])
    return grid, cum


def arc_length(shape: Any, theta: ArrayLike, samples: int = 4096) -> NDArray[np.float64]:
    """Arc length from the EFD parameter 0 to ``theta`` (mod 2π) along the curve, ``(...)``.

    The EFD parameter is only approximately proportional to arc length (eq. (4) samples
    by arc length, the truncated series does not keep it exactly), so spacing along the
    curve is measured in true length: the trapezoid rule on ``‖x'(θ)‖`` over ``samples``
    intervals, interpolated.
    """
    grid, cum = _arc_table(shape, samples)
    return np.interp(np.mod(np.asarray(theta, dtype=np.float64), 2.0 * np.pi), grid, cum)


#: grid of slot phases per desired gap before the local refinement of :func:`slot_error`
_SLOT_PHASES_PER_GAP = 32


def slot_error(shapes: Any, pos: ArrayLike, config: Any) -> NDArray[np.float64]:
    """MPE2 ``simple_formation``'s formation metric on our curves, ``(B,)``.

    N slots lie along the curve at arc positions ``s₀ + k·g*`` (g* the task's desired gap,
    :func:`formation_env.task.spacing.desired_gap`); the robots are assigned to them by
    the Hungarian algorithm (``scipy.optimize.linear_sum_assignment``) on the Euclidean
    distances, and the mean assigned distance is minimised over the phase s₀ (a grid of
    32 phases per gap, then a bounded scalar refinement around the best). MPE2 anchors its
    circle's slots at one agent instead; the minimum over the phase is the fairer
    version of the same number. A loop over episodes: evaluation only.

    Args:
        shapes: one shape per episode (length B).
        pos: ``(B, N, 2)`` positions.
        config: the task (its ``spacing``, ``d_des``).
    """
    from scipy.optimize import linear_sum_assignment, minimize_scalar

    from formation_env.task.spacing import desired_gap

    p = np.asarray(pos, dtype=np.float64)
    B, N, _ = p.shape
    out = np.empty(B)
    for b in range(B):
        shape = shapes[b]
        table = shape.arc_table
        P = table.perimeter
        gap = float(desired_gap(config.spacing, config.d_des, P, N)[0])
        period = gap if config.spacing == "even" else P
        grid_theta = np.linspace(0.0, 2.0 * np.pi, len(table.s))

        def cost(
            s0: float,
            shape: Any = shape,
            here: NDArray = p[b],
            arc: Any = (gap, P, table.s, grid_theta),
        ) -> float:
            g, per, s_nodes, theta_nodes = arc
            s = np.mod(s0 + g * np.arange(N), per)
            slots = shape.efd(np.interp(s, s_nodes, theta_nodes))  # (N, 2)
            c = np.linalg.norm(here[:, None, :] - slots[None, :, :], axis=-1)  # (N, N)
            rows, cols = linear_sum_assignment(c)
            return float(c[rows, cols].mean())

        n_grid = max(8, int(math.ceil(_SLOT_PHASES_PER_GAP * period / gap)))
        step = period / n_grid
        values = [cost(i * step) for i in range(n_grid)]
        best = int(np.argmin(values))
        s_best = best * step
        res = minimize_scalar(
            cost, bounds=(s_best - step, s_best + step), method="bounded",
            options={"xatol": 1e-6 * gap},
        )  # fmt: skip
        out[b] = min(values[best], float(res.fun))
    return out


def spacing_cv(shape: Any, pos: ArrayLike) -> NDArray[np.float64]:
    """Coefficient of variation (std / mean) of the arc-length gaps between consecutive
    robots around the curve, ``(B,)``; NaN for N = 1.

    Each robot is projected onto the curve (``shape.closest``); the N gaps between
    neighbours in arc-length order (cyclic, summing to the perimeter) are compared. 0 is
    an even spread over the whole curve; an evenly spaced chain of d_des that covers only
    part of it has a large CV (one long gap).

    Args:
        shape: the target shape.
        pos: ``(B, N, 2)`` positions.
    """
    p = np.asarray(pos, dtype=np.float64)
    B, N, _ = p.shape
    if N < 2:
        return np.full(B, np.nan)
    theta, _ = shape.closest(p)  # (B, N)
    grid, cum = _arc_table(shape, 4096)
    s = np.sort(np.interp(theta, grid, cum), axis=1)  # (B, N) arc length of each robot
    total = cum[-1]  # the perimeter
    gaps = np.diff(np.concatenate([s, s[:, :1] + total], axis=1), axis=1)  # (B, N)
    return gaps.std(axis=1) / gaps.mean(axis=1)


def saturated_fraction(actions: ArrayLike, dynamics: str, tol: float = 1e-6) -> NDArray[np.float64]:
    """Fraction of (step, robot) commands at an actuator limit, ``(B,)``.

    Unicycles saturate per channel (``|u1| = v_max`` or ``|u2| = w_max``: any normalised
    component at ±1); point robots saturate their speed (``‖v‖ = v_max``: the normalised
    vector's norm at 1), which is how the env limits them.

    Args:
        actions: ``(B, T, N, 2)`` normalised actions (clipped to [−1, 1]).
        dynamics: ``"unicycle"`` or ``"point"``.
        tol: how close to the limit counts as saturated.
    """
    a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
    if a.shape[1] == 0:
        return np.zeros(a.shape[0])
    if dynamics == "unicycle":
        sat = (np.abs(a) >= 1.0 - tol).any(axis=-1)
    else:
        sat = np.linalg.norm(a, axis=-1) >= 1.0 - tol
    return sat.mean(axis=(1, 2))


def control_effort(actions: ArrayLike) -> NDArray[np.float64]:
    """Mean over steps and robots of the mean squared normalised action, ``(B,)``.

    This is minus the env's ``effort`` reward term (:func:`formation_env.metrics.
    action_effort`), so effort means the same thing in training and evaluation.
    """
    a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)  # (B, T, N, 2)
    if a.shape[1] == 0:
        return np.zeros(a.shape[0])
    return metrics.action_effort(a).mean(axis=(1, 2))


def mean_ci(values: ArrayLike, confidence: float = 0.95) -> tuple[float, float, float, int]:
    """Mean and Student-t confidence interval of the finite values (``scipy.stats.t``).

    Returns:
        ``(mean, low, high, n)``; NaNs when no value is finite; the interval collapses to
        the mean for n = 1 or zero spread (where scipy's interval would be NaN).
    """
    from scipy import stats

    x = np.asarray(values, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    m = float(x.mean())
    sem = float(stats.sem(x)) if n > 1 else 0.0
    if sem == 0.0:
        return m, m, m, n
    lo, hi = stats.t.interval(confidence, n - 1, loc=m, scale=sem)
    return m, float(lo), float(hi), n


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion (well behaved at 0 % and 100 %).

    ``scipy.stats.binomtest(successes, n).proportion_ci(method="wilson")``; NaNs for n = 0.

    Raises:
        ValueError: ``n < 0`` or ``successes`` outside ``[0, n]``.
    """
    from scipy import stats

    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return math.nan, math.nan
    ci = stats.binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)
