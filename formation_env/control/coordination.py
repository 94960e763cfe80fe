"""Coordination control, eq. (18): linear springs to the two nearest neighbours.

Each robot is tied to its two nearest neighbours p, q by springs of rest length d_des::

    u_coord_i = Σ_{s ∈ {p, q}} k · (d_des − d_is) · (p_i − p_s) / ‖p_i − p_s‖     (18)

Written with the sensed relative position ``rel = p_s − p_i`` this is
``Σ k · (d_is − d_des) · rel / d_is``: a stretched spring pulls towards the neighbour, a
compressed one pushes away. The law only needs what an onboard range sensor gives
(``rel`` and whether the neighbour is seen), so the environments can drive it from
observations.

Choices made here (see :class:`~formation_env.control.params.ControllerParams`):
    * A spring is off when its slot is masked or the neighbour is farther than the cut-off
      radius (section 4.1: "deactivate spring forces if the distance exceeds a threshold").
    * The spring constant is per robot, so k can be 2 far from the curve and 1 near it.
    * Optional damping acts on the rate of change of the spring length, estimated by a
      backward difference of the previous step's length in the same slot.
    * Coinciding robots: the unit direction ``rel / d`` is replaced by 0 when
      ``d < 1e-12``, so the law never divides by zero (the other terms separate them).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["spring_velocity", "spring_constant", "COINCIDENCE_EPS"]

#: below this distance two robots count as coinciding (direction undefined -> 0)
COINCIDENCE_EPS: float = 1e-12


def spring_constant(
    abs_f: NDArray[np.float64],
    in_phase2: NDArray[np.bool_],
    k_far: float,
    k_near: float,
    switch_distance: float,
) -> NDArray[np.float64]:
    """The adaptive spring constant of section 5: k_far far from the curve, k_near near it.

    Args:
        abs_f: ``|F|`` at each robot ``(B, N)`` (F is a first-order signed distance).
        in_phase2: robots already on the curve ``(B, N)``; they always use ``k_near``.
        k_far: spring constant far from the curve (paper: 2).
        k_near: spring constant near the curve (paper: 1).
        switch_distance: ``|F|`` below which a robot is near.

    Returns:
        k per robot ``(B, N)``.
    """
    near = in_phase2 | (abs_f < switch_distance)
    return np.where(near, k_near, k_far)


def spring_velocity(
    rel: NDArray[np.float64],
    mask: NDArray[np.bool_],
    d_des: float,
    k: NDArray[np.float64] | float,
    cutoff: float,
    damping: float = 0.0,
    prev_dist: NDArray[np.float64] | None = None,
    dt: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Velocity contribution of the two springs of eq. (18), with cut-off and damping.

    Args:
        rel: neighbour minus own position ``(B, N, 2, 2)`` (slot, xy).
        mask: sensed neighbours ``(B, N, 2)``.
        d_des: rest length of the springs.
        k: spring constant, scalar or per robot ``(B, N)``.
        cutoff: springs to neighbours farther than this are off.
        damping: gain on ``d(d_is)/dt``; 0 disables it.
        prev_dist: spring lengths of the previous step ``(B, N, 2)`` (NaN = unknown), for
            damping only.
        dt: period used for the damping's backward difference.

    Returns:
        ``(u, dist, active)``: the velocity ``(B, N, 2)``, the spring lengths
        ``(B, N, 2)`` and which springs acted ``(B, N, 2)``.
    """
    dist = np.sqrt(np.einsum("bnsk,bnsk->bns", rel, rel))  # (B, N, 2)
    active = mask & (dist <= cutoff)
    safe = np.where(dist > COINCIDENCE_EPS, dist, 1.0)
    unit = np.where((dist > COINCIDENCE_EPS)[..., None], rel / safe[..., None], 0.0)  # (B,N,2,2)
    stretch = dist - d_des  # (B, N, 2), > 0: pull towards the neighbour
    if damping > 0.0 and prev_dist is not None and dt is not None:
        rate = (dist - prev_dist) / dt
        rate = np.where(np.isfinite(rate), rate, 0.0)
        stretch = stretch + damping * rate
    mag = np.where(active, stretch, 0.0)  # (B, N, 2)
    k_arr = np.asarray(k, dtype=np.float64)
    if k_arr.ndim == 2:
        k_arr = k_arr[..., None]  # (B, N, 1)
    u = np.einsum("bns,bnsk->bnk", k_arr * mag, unit)  # (B, N, 2)
    return u, dist, active
