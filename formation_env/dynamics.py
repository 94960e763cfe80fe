"""Robot dynamics of the paper, eq. (6) and eq. (16): pure, batch-first functions.

Every environment, the analytic controller, the paper reproduction and the benchmarks step
robots through these functions, so that there is exactly one definition of the motion
models. All functions accept arbitrary leading batch dimensions (typically ``(B, N)``: B
swarms of N robots) and never loop in Python.

Point particle, eq. (16)
    ``ṗ = v``. With the velocity held constant over a control period (zero-order hold),
    ``p[k+1] = p[k] + dt·v`` is the *exact* solution, not an Euler approximation. The speed
    ``‖v‖`` is saturated to ``v_max`` first, preserving the direction.

Unicycle, eq. (6)
    ``ẋ = cos θ·u1, ẏ = sin θ·u1, θ̇ = u2``. The inputs are clipped to the actuator box
    ``|u1| ≤ v_max, |u2| ≤ w_max`` and held over the period. The closed-form solution is the
    circular arc ``x' = x + (u1/u2)·(sin(θ + u2·dt) − sin θ)`` (and likewise for y); we use
    the algebraically identical form ``x' = x + u1·dt·sinc(u2·dt/2)·cos(θ + u2·dt/2)``,
    which is exact, smooth and free of the 0/0 at ``u2 → 0`` (where it reduces to the
    straight line). The heading is wrapped to (−π, π].

Default control period and limits (our choice, the paper gives none)
    ``DEFAULT_DT = 0.05 s``: the fastest closed-loop rate of the controller is λ = 3 1/s
    (eq. (20), (28)) and the Samson gains are of the same order, so λ·dt = 0.15 keeps the
    sampled loop well inside its stability region and the filter of eq. (10) with η ≈ 0.9
    has a time constant of ≈ 0.5 s ≫ dt. 40 s of simulation is then 800 steps.
    ``DEFAULT_V_MAX = 1.0``: shapes are about unit size (architecture), so a robot crosses
    a shape in about 2 s, and the paper's start (2.5, −2) reaches the curve in a few
    seconds, as in Fig. 5 and Fig. 8.
    ``DEFAULT_W_MAX = 3.0 rad/s``: lets a unicycle at full speed turn on a radius of
    v_max/w_max ≈ 0.33, smaller than the features of the 7-harmonic star, i.e. the
    curvature of the formation curves is feasible with margin.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_DT",
    "DEFAULT_V_MAX",
    "DEFAULT_W_MAX",
    "wrap_angle",
    "saturate_speed",
    "saturate_unicycle",
    "point_step",
    "unicycle_step",
    "unicycle_rk4_step",
]

#: control / integration period in seconds (our choice, see module docstring)
DEFAULT_DT: float = 0.05
#: maximum linear speed (units of shape size per second) for both robot models
DEFAULT_V_MAX: float = 1.0
#: maximum angular rate of a unicycle in rad/s
DEFAULT_W_MAX: float = 3.0


def _as_float_array(x: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not math.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    return dt


def _check_limit(limit: float | None, name: str) -> float:
    """Return the limit as a float; ``None`` means no limit (``inf``)."""
    if limit is None:
        return math.inf
    value = float(limit)
    if math.isnan(value) or value <= 0.0:
        raise ValueError(f"{name} must be positive (or None/inf for no limit), got {limit!r}")
    return value


def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to (−π, π].

    Args:
        a: angles in radians, any shape.

    Raises:
        ValueError: NaN or inf (an angle that cannot be wrapped).

    Returns:
        The wrapped angles, same shape. ``π`` maps to ``π`` and ``−π`` maps to ``π``, so the
        interval is half-open on the left as documented in the architecture.
    """
    a = _as_float_array(a, "angle")
    # (-pi, pi]: -((-a + pi) mod 2pi - pi) maps pi -> pi and -pi -> pi
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def saturate_speed(vel: ArrayLike, v_max: float | None) -> NDArray[np.float64]:
    """Scale velocity vectors down to the norm ``v_max``, keeping their direction.

    Args:
        vel: velocities ``(..., 2)``.
        v_max: maximum speed; ``None`` or ``inf`` disables the saturation.

    Returns:
        The saturated velocities ``(..., 2)``.

    Raises:
        ValueError: on NaN/inf in ``vel``, a wrong last dimension, or a non-positive limit.
    """
    vel = _as_float_array(vel, "vel")
    if vel.ndim < 1 or vel.shape[-1] != 2:
        raise ValueError(f"vel must have shape (..., 2), got {vel.shape}")
    vmax = _check_limit(v_max, "v_max")
    if math.isinf(vmax):
        return vel.copy()
    speed = np.sqrt(np.sum(vel * vel, axis=-1, keepdims=True))  # (..., 1)
    scale = np.minimum(1.0, vmax / np.maximum(speed, 1e-300))
    return vel * scale


def saturate_unicycle(
    u: ArrayLike, v_max: float | None = DEFAULT_V_MAX, w_max: float | None = DEFAULT_W_MAX
) -> NDArray[np.float64]:
    """Clip unicycle inputs to the actuator box ``|u1| ≤ v_max``, ``|u2| ≤ w_max``.

    The paper (section 4.4) saturates inputs that exceed the physical limits; clipping each
    channel separately is what a motor driver does.

    Args:
        u: inputs ``(..., 2)`` = (u1 linear speed, u2 angular rate).
        v_max: linear speed limit; ``None``/``inf`` = none.
        w_max: angular rate limit; ``None``/``inf`` = none.

    Returns:
        The clipped inputs ``(..., 2)``.
    """
    u = _as_float_array(u, "u")
    if u.ndim < 1 or u.shape[-1] != 2:
        raise ValueError(f"u must have shape (..., 2), got {u.shape}")
    vmax = _check_limit(v_max, "v_max")
    wmax = _check_limit(w_max, "w_max")
    out = np.empty_like(u)
    out[..., 0] = np.clip(u[..., 0], -vmax, vmax)
    out[..., 1] = np.clip(u[..., 1], -wmax, wmax)
    return out


def point_step(
    pos: ArrayLike, vel: ArrayLike, dt: float = DEFAULT_DT, v_max: float | None = DEFAULT_V_MAX
) -> NDArray[np.float64]:
    """Advance point particles, eq. (16), by one period with a held velocity.

    Args:
        pos: positions ``(..., 2)``.
        vel: commanded velocities ``(..., 2)`` (broadcastable to ``pos``).
        dt: period in seconds.
        v_max: speed limit applied to ``vel`` first; ``None``/``inf`` = none.

    Returns:
        The next positions ``(..., 2)``; exact for a zero-order-hold input.
    """
    pos = _as_float_array(pos, "pos")
    if pos.ndim < 1 or pos.shape[-1] != 2:
        raise ValueError(f"pos must have shape (..., 2), got {pos.shape}")
    dt = _check_dt(dt)
    v = saturate_speed(vel, v_max)
    try:
        return pos + dt * v
    except ValueError as exc:
        raise ValueError(f"vel shape {v.shape} does not broadcast to pos {pos.shape}") from exc


def _check_pose_u(pose: ArrayLike, u: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    pose = _as_float_array(pose, "pose")
    if pose.ndim < 1 or pose.shape[-1] != 3:
        raise ValueError(f"pose must have shape (..., 3) = (x, y, heading), got {pose.shape}")
    u = _as_float_array(u, "u")
    if u.ndim < 1 or u.shape[-1] != 2:
        raise ValueError(f"u must have shape (..., 2) = (u1, u2), got {u.shape}")
    try:
        np.broadcast_shapes(pose.shape[:-1], u.shape[:-1])
    except ValueError as exc:
        raise ValueError(f"u shape {u.shape} does not broadcast to pose {pose.shape}") from exc
    return pose, u


def unicycle_step(
    pose: ArrayLike,
    u: ArrayLike,
    dt: float = DEFAULT_DT,
    v_max: float | None = DEFAULT_V_MAX,
    w_max: float | None = DEFAULT_W_MAX,
) -> NDArray[np.float64]:
    """Advance unicycles, eq. (6), by one period: exact arc integration of held inputs.

    Args:
        pose: poses ``(..., 3)`` = (x, y, heading).
        u: inputs ``(..., 2)`` = (u1, u2), clipped to the limits before integration.
        dt: period in seconds.
        v_max: linear speed limit; ``None``/``inf`` = none.
        w_max: angular rate limit; ``None``/``inf`` = none.

    Returns:
        The next poses ``(..., 3)`` with the heading wrapped to (−π, π].
    """
    pose, u = _check_pose_u(pose, u)
    dt = _check_dt(dt)
    u = saturate_unicycle(u, v_max, w_max)
    v = u[..., 0]
    w = u[..., 1]
    th = pose[..., 2]
    half = 0.5 * w * dt
    # chord length of the arc: v·dt·sin(half)/half; np.sinc(x) = sin(πx)/(πx)
    chord = v * dt * np.sinc(half / np.pi)
    mid = th + half
    shape = np.broadcast_shapes(pose.shape, u.shape[:-1] + (3,))
    out = np.empty(shape, dtype=np.float64)
    out[..., 0] = pose[..., 0] + chord * np.cos(mid)
    out[..., 1] = pose[..., 1] + chord * np.sin(mid)
    out[..., 2] = wrap_angle(th + w * dt)
    return out


def unicycle_rk4_step(
    pose: ArrayLike,
    u: ArrayLike,
    dt: float = DEFAULT_DT,
    v_max: float | None = DEFAULT_V_MAX,
    w_max: float | None = DEFAULT_W_MAX,
) -> NDArray[np.float64]:
    """Advance unicycles by one classical Runge-Kutta-4 step (held inputs).

    Kept as an independent integrator to cross-check :func:`unicycle_step` in the tests;
    its local error is O(dt⁵), so it agrees with the exact arc to ~1e-9 at the defaults.

    Args:
        pose: poses ``(..., 3)``.
        u: inputs ``(..., 2)``, clipped to the limits first.
        dt: period in seconds.
        v_max: linear speed limit.
        w_max: angular rate limit.

    Returns:
        The next poses ``(..., 3)``, heading wrapped.
    """
    pose, u = _check_pose_u(pose, u)
    dt = _check_dt(dt)
    u = saturate_unicycle(u, v_max, w_max)
    v = u[..., 0]
    w = u[..., 1]

    def f(p: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([v * np.cos(p[..., 2]), v * np.sin(p[..., 2]), w], axis=-1)

    p0 = np.broadcast_to(pose, np.broadcast_shapes(pose.shape, u.shape[:-1] + (3,)))
    k1 = f(p0)
    k2 = f(p0 + 0.5 * dt * k1)
    k3 = f(p0 + 0.5 * dt * k2)
    k4 = f(p0 + dt * k3)
    out = p0 + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    out[..., 2] = wrap_angle(out[..., 2])
    return out
