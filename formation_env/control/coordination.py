"""Coordination control, eq. (18): springs to the two nearest neighbours.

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
    * ``spring_model="linear"`` is eq. (18). ``"barrier"`` (ours) keeps it for a stretched
      spring and stiffens a compressed one by ``d_des / d``: the force is
      ``k (d − d_des) d_des / d``, identical to first order at ``d = d_des`` (same
      equilibrium and stiffness) but growing towards contact. Section 4.1 notes that the
      linear model "makes sense if the deflection is small"; at large compression it is too
      weak to keep robots apart against the pull of λ = 3 (docs/paper.md, linear
      springs). The factor is capped at 10
      (``d ≥ d_des / 10``).
    * Optional damping acts on the rate of change of the spring length, estimated by a
      backward difference of the previous step's length in the same slot.
    * Coinciding robots: the unit direction ``rel / d`` is replaced by 0 when
      ``d < 1e-12``, so the law never divides by zero (the other terms separate them).

On the curve (phase 2) the formation is one-dimensional, and :func:`chain_springs` keeps,
of the two sensed neighbours, only the nearest ahead and the nearest behind along the
tangent; :func:`curve_spring_velocity` then gives the springs' tangential action.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "COINCIDENCE_EPS",
    "SPRING_MODELS",
    "chain_springs",
    "compressed_normal_velocity",
    "curve_spring_velocity",
    "spring_constant",
    "spring_stretch",
    "spring_velocity",
]

#: below this distance two robots count as coinciding (direction undefined -> 0)
COINCIDENCE_EPS: float = 1e-12

SPRING_MODELS = ("linear", "barrier")

#: the barrier factor d_des / d is capped at this value
_BARRIER_CAP: float = 10.0


def spring_stretch(
    dist: NDArray[np.float64], d_des: float, model: str = "linear"
) -> NDArray[np.float64]:
    """Signed spring deflection that multiplies k: ``d − d_des`` (or its barrier form).

    Args:
        dist: spring lengths ``(...)``.
        d_des: rest length.
        model: ``"linear"`` (eq. (18)) or ``"barrier"`` (compression stiffened by
            ``d_des / d``, capped at 10).

    Returns:
        The deflection ``(...)``; > 0 pulls towards the neighbour.
    """
    lin = dist - d_des
    if model == "linear":
        return lin
    factor = d_des / np.maximum(dist, d_des / _BARRIER_CAP)
    return np.where(lin < 0.0, lin * factor, lin)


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
    *,
    damping: float = 0.0,
    prev_dist: NDArray[np.float64] | None = None,
    dt: float | None = None,
    model: str = "linear",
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
        model: ``"linear"`` or ``"barrier"`` (see :func:`spring_stretch`).

    Returns:
        ``(u, dist, active)``: the velocity ``(B, N, 2)``, the spring lengths
        ``(B, N, 2)`` and which springs acted ``(B, N, 2)``.
    """
    dist = np.sqrt(np.einsum("bnsk,bnsk->bns", rel, rel))  # (B, N, 2)
    active = mask & (dist <= cutoff)
    unit = _unit(rel, dist)  # (B, N, 2, 2)
    stretch = spring_stretch(dist, d_des, model)  # (B, N, 2), > 0: pull towards the neighbour
    if damping > 0.0 and prev_dist is not None and dt is not None:
        with np.errstate(invalid="ignore"):
            rate = (dist - prev_dist) / dt
        stretch = stretch + damping * np.where(np.isfinite(rate), rate, 0.0)
    mag = np.where(active, stretch, 0.0)  # (B, N, 2)
    k_arr = np.asarray(k, dtype=np.float64)
    if k_arr.ndim == 2:
        k_arr = k_arr[..., None]  # (B, N, 1)
    u = np.einsum("bns,bnsk->bnk", k_arr * mag, unit)  # (B, N, 2)
    return u, dist, active


def _unit(rel: NDArray[np.float64], dist: NDArray[np.float64]) -> NDArray[np.float64]:
    """``rel / dist`` with 0 where the robots coincide; ``rel (..., 2)``, ``dist (...)``."""
    ok = dist > COINCIDENCE_EPS
    return np.where(ok[..., None], rel / np.where(ok, dist, 1.0)[..., None], 0.0)


def chain_springs(
    rel: NDArray[np.float64], active: NDArray[np.bool_], t_hat: NDArray[np.float64]
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Keep one spring per side along the curve: the nearest ahead and the nearest behind.

    With two-nearest-neighbour springs, the end robot of an open chain is also tied to the
    robot two places away; its force balance ``(g − d_des) + (2g − d_des) = 0`` compresses
    the whole chain to ``g = 2/3 · d_des`` (docs/paper.md, two-nearest-neighbour springs).
    On the curve a robot's natural neighbours are the adjacent ones, so when both
    sensed neighbours lie on the same side (same sign of ``t̂ · rel``) the farther spring is
    dropped. Interior robots, and every robot of a closed ring, are unaffected.

    Args:
        rel: neighbour minus own position ``(..., 2, 2)``.
        active: springs in range ``(..., 2)`` (slot 0 nearer than slot 1).
        t_hat: unit curve tangent at each robot ``(..., 2)``.

    Returns:
        ``(acting, s)``: the springs kept ``(..., 2)`` and the signed tangential offsets
        ``s = t̂ · rel`` ``(..., 2)``.
    """
    s = np.einsum("...sk,...k->...s", rel, t_hat)
    same_side = active[..., 0] & active[..., 1] & (np.sign(s[..., 0]) == np.sign(s[..., 1]))
    acting = active.copy()
    acting[..., 1] &= ~same_side
    return acting, s


def curve_spring_velocity(
    rel: NDArray[np.float64],
    active: NDArray[np.bool_],
    dist: NDArray[np.float64],
    d_des: float,
    k: NDArray[np.float64] | float,
    t_hat: NDArray[np.float64],
    *,
    neighbor_on_curve: NDArray[np.bool_] | None = None,
    model: str = "linear",
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Tangential action of the springs for robots on the curve (phase 2).

    The chain's springs (:func:`chain_springs`) are projected on the tangent; the result
    moves the robot's own curve parameter (see :mod:`formation_env.control.controller`).
    A spring to a neighbour that is not on the curve yet only pushes (its attraction is
    dropped), so a robot on the curve is not dragged under a robot that is still landing.

    Args:
        rel: neighbour minus own position ``(M, 2, 2)``.
        active: springs in range ``(M, 2)``.
        dist: spring lengths ``(M, 2)``.
        d_des: rest length.
        k: spring constant, scalar or ``(M,)``.
        t_hat: unit tangent at each robot ``(M, 2)``.
        neighbor_on_curve: ``(M, 2)`` whether each neighbour is on the curve (None = all).
        model: spring model (see :func:`spring_stretch`).

    Returns:
        ``(u_t, acting)``: the tangential spring velocity ``(M, 2)`` (a multiple of ``t̂``)
        and the springs that acted ``(M, 2)``.
    """
    acting, s = chain_springs(rel, active, t_hat)
    stretch = spring_stretch(dist, d_des, model)
    if neighbor_on_curve is not None:
        stretch = np.where(neighbor_on_curve, stretch, np.minimum(stretch, 0.0))
    cos = s / np.maximum(dist, COINCIDENCE_EPS)  # (M, 2)
    mag = np.where(acting, stretch * cos, 0.0)
    k_arr = np.asarray(k, dtype=np.float64)
    if k_arr.ndim == 1:
        k_arr = k_arr[:, None]
    return np.sum(k_arr * mag, axis=-1)[:, None] * t_hat, acting


def compressed_normal_velocity(
    rel: NDArray[np.float64],
    acting: NDArray[np.bool_],
    dist: NDArray[np.float64],
    d_des: float,
    k: NDArray[np.float64] | float,
    t_hat: NDArray[np.float64],
    *,
    model: str = "linear",
) -> NDArray[np.float64]:
    """Normal part of the *compressed* springs of robots on the curve.

    A compressed spring is the law's only collision avoidance; dropping its normal part
    would let a robot that lands right above (or below) a robot on the curve come as close
    as the landing law pushes it. A stretched spring's normal part is still dropped: it
    could only pull the robot off the curve.

    Args:
        rel: neighbour minus own position ``(M, 2, 2)``.
        acting: springs that act ``(M, 2)``.
        dist: spring lengths ``(M, 2)``.
        d_des: rest length.
        k: spring constant, scalar or ``(M,)``.
        t_hat: unit tangent ``(M, 2)``.
        model: spring model.

    Returns:
        The normal repulsion velocity ``(M, 2)``.
    """
    comp = np.where(acting, np.minimum(spring_stretch(dist, d_des, model), 0.0), 0.0)
    k_arr = np.asarray(k, dtype=np.float64)
    if k_arr.ndim == 1:
        k_arr = k_arr[:, None]
    u = np.einsum("ms,msk->mk", k_arr * comp, _unit(rel, dist))
    return u - np.sum(u * t_hat, axis=-1, keepdims=True) * t_hat
