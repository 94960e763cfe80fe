"""Nonholonomic tracking, eq. (8)-(15): a unicycle follows its virtual reference particle.

Section 4.4 turns the point-particle controller into a controller for unicycles: each
robot integrates a *virtual* point particle with the point law and tracks it. The
reference's velocity and acceleration are not known in closed form, so, as in the paper:

1. low-pass filter the reference position, eq. (10): ``p_f[k] = η p_f[k−1] + (1−η) p_r[k]``;
2. differentiate by backward differences, eq. (11): ``ṗ_f[k] = (p_f[k] − p_f[k−1]) / T``
   and ``p̈_f[k] = (ṗ_f[k] − ṗ_f[k−1]) / T``;
3. reference inputs, eq. (9) as corrected in the errata: ``θ_r = atan2(ẏ, ẋ)`` (held while
   the reference is nearly at rest), ``u1r = ẋ cos θ_r + ẏ sin θ_r``,
   ``u2r = (ẋ ÿ − ẏ ẍ) / (ẋ² + ẏ²)`` (0 at rest, clamped);
4. Samson's law with the lateral term the printed eq. (15) lost::

       e = R(θ) (p − p_r),  e3 = wrap(θ − θ_r)                                   (12)-(13)
       u1 = −k1 e1 + u1r cos e3
       u2 = −k_lat u1r sinc(e3) e2 − k2 e3 + u2r                                 (15)

   With ``V = (e1² + e2²)/2 + e3²/(2 k_lat)`` one gets ``V̇ = −k1 e1² − (k2/k_lat) e3² ≤ 0``
   while the reference keeps moving.

Which reference the robot tracks (our reading): the robot tracks the *filtered*
particle ``(p_f, θ_r, u1r, u2r)``, whose pose and inputs all come from one signal and so
satisfy the nonholonomic model (8), as Samson's theorem requires. Comparing the robot with
the raw ``p_r`` instead mixes a position with a heading that lags it by the filter's delay
``τ = η T / (1 − η)``; on a curve of curvature κ that inconsistency leaves a steady
lateral error ``e2 ≈ k2 κ τ / k_lat``, as large as the acceptance bound on a unit
circle (docs/paper.md, tracking the raw particle). The filtered path itself cuts corners
by only ``R (Ω τ)² / 2``. The backward difference of eq. (11) is the
derivative half a sample earlier, so the tracked heading is advanced by ``u2r · T / 2``
(:func:`tracked_heading`), which removes the steady error that the delay left.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from formation_env.dynamics import wrap_angle

__all__ = [
    "sinc",
    "filter_update",
    "reference_inputs",
    "tracked_heading",
    "tracking_errors",
    "samson_control",
]


def sinc(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unnormalised ``sin(x)/x`` with ``sinc(0) = 1`` (no 0/0)."""
    return np.sinc(np.asarray(x, dtype=np.float64) / np.pi)


def filter_update(
    filt_pos: NDArray[np.float64],
    filt_vel: NDArray[np.float64],
    ref_pos: NDArray[np.float64],
    eta: float,
    dt: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """One step of the low-pass filter, eq. (10), and the backward differences, eq. (11).

    Args:
        filt_pos: previous filtered position ``p_f[k−1]`` ``(..., 2)``.
        filt_vel: previous velocity estimate ``ṗ_f[k−1]`` ``(..., 2)``.
        ref_pos: the present reference ``p_r[k]`` ``(..., 2)``.
        eta: η of eq. (10).
        dt: sampling time T.

    Returns:
        ``(p_f[k], ṗ_f[k], p̈_f[k])``, each ``(..., 2)``.
    """
    new_pos = eta * filt_pos + (1.0 - eta) * ref_pos
    new_vel = (new_pos - filt_pos) / dt
    acc = (new_vel - filt_vel) / dt
    return new_pos, new_vel, acc


def reference_inputs(
    vel: NDArray[np.float64],
    acc: NDArray[np.float64],
    theta_held: NDArray[np.float64],
    rest_speed: float,
    u2r_max: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Reference inputs of the virtual robot, eq. (9) (errata-corrected).

    Args:
        vel: reference velocity ``(..., 2)``.
        acc: reference acceleration ``(..., 2)``.
        theta_held: last valid reference heading ``(...)``.
        rest_speed: below this speed the heading is held and ``u2r`` is 0.
        u2r_max: clamp of ``|u2r|`` (the backward-difference acceleration is noisy at
            phase switches and saturation corners).

    Returns:
        ``(u1r, u2r, theta_r)``, each ``(...)``.
    """
    vx, vy = vel[..., 0], vel[..., 1]
    speed2 = vx * vx + vy * vy
    moving = speed2 > rest_speed * rest_speed
    theta_r = np.where(moving, np.arctan2(vy, vx), theta_held)
    u1r = vx * np.cos(theta_r) + vy * np.sin(theta_r)
    num = vx * acc[..., 1] - vy * acc[..., 0]
    u2r = np.where(moving, num / np.where(moving, speed2, 1.0), 0.0)
    u2r = np.clip(u2r, -u2r_max, u2r_max)
    return u1r, u2r, theta_r


def tracked_heading(
    theta_r: NDArray[np.float64], u2r: NDArray[np.float64], dt: float
) -> NDArray[np.float64]:
    """Reference heading advanced by half a sample, ``wrap(θ_r + u2r·T/2)``.

    The backward difference ``(p_f[k] − p_f[k−1]) / T`` is the exact velocity at
    ``k − 1/2`` (for a path of constant curvature and speed); advancing the heading by
    ``u2r·T/2`` removes that half-sample lag.
    """
    return wrap_angle(theta_r + 0.5 * dt * u2r)


def tracking_errors(
    pose: NDArray[np.float64], ref_pos: NDArray[np.float64], theta_r: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Tracking errors in the robot frame, eq. (12)-(13).

    Args:
        pose: robot poses ``(..., 3)``.
        ref_pos: reference positions ``(..., 2)``.
        theta_r: reference headings ``(...)``.

    Returns:
        ``(e1, e2, e3)`` stacked ``(..., 3)``, with ``e3`` wrapped to (−π, π].
    """
    th = pose[..., 2]
    c, s = np.cos(th), np.sin(th)
    dx = pose[..., 0] - ref_pos[..., 0]
    dy = pose[..., 1] - ref_pos[..., 1]
    e1 = c * dx + s * dy
    e2 = -s * dx + c * dy
    e3 = wrap_angle(th - theta_r)
    return np.stack([e1, e2, e3], axis=-1)


def samson_control(
    errors: NDArray[np.float64],
    u1r: NDArray[np.float64],
    u2r: NDArray[np.float64],
    *,
    k1: float,
    k2: float,
    k_lat: float,
) -> NDArray[np.float64]:
    """Samson's tracking law, eq. (15) with the e2 term restored (errata).

    Args:
        errors: ``(e1, e2, e3)`` ``(..., 3)``.
        u1r: reference linear speed ``(...)``.
        u2r: reference angular rate ``(...)``.
        k1: longitudinal gain.
        k2: heading gain.
        k_lat: lateral gain.

    Returns:
        The unsaturated inputs ``(u1, u2)`` ``(..., 2)``.
    """
    e1, e2, e3 = errors[..., 0], errors[..., 1], errors[..., 2]
    u1 = -k1 * e1 + u1r * np.cos(e3)
    u2 = -k_lat * u1r * sinc(e3) * e2 - k2 * e3 + u2r
    return np.stack([u1, u2], axis=-1)
