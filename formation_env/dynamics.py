"""Robot dynamics of the paper, eq. (6) and eq. (16): pure, batch-first functions.

Every environment, the analytic controller, the paper reproduction and the benchmarks step
robots through these functions, so that there is exactly one definition of the motion
models. The formulas are written once, as compiled per-robot functions
(:func:`unicycle_update`, :func:`point_update`, :func:`clip_unicycle`,
:func:`scale_point_velocity`, :func:`wrap_heading`); the fused step compiles them in
(``inline="always"``), and the public array functions (:func:`unicycle_step`,
:func:`point_step`, ...) validate their input and run them in one compiled loop over the
flattened robots. So every path computes the same bits, and none loops in Python. The
array functions accept arbitrary leading batch dimensions (typically ``(B, N)``: B swarms
of N robots). The plain-numpy formulas survive as the test oracle
(``tests/numpy_oracle.py``).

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

Default control period and limits
    :data:`DEFAULT_DT`, :data:`DEFAULT_V_MAX`, :data:`DEFAULT_W_MAX`, from
    :mod:`formation_env.limits` (where their reasons are).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

# the cache locator must be installed before a kernel is decorated (see _numba_cache)
from formation_env import _numba_cache  # noqa: F401
from formation_env.angles import mod_2pi
from formation_env.limits import DEFAULT_DT, DEFAULT_V_MAX, DEFAULT_W_MAX

__all__ = [
    "DEFAULT_DT",
    "DEFAULT_V_MAX",
    "DEFAULT_W_MAX",
    "UnicycleUpdate",
    "unicycle_update",
    "point_update",
    "clip_unicycle",
    "scale_point_velocity",
    "wrap_heading",
    "wrap_angle",
    "saturate_speed",
    "saturate_unicycle",
    "point_step",
    "unicycle_step",
    "unicycle_rk4_step",
]


_EPS = float(np.finfo(np.float64).eps)
#: |y| up to which :func:`_cos_small` is a polynomial (its truncation error there is
#: below 1e-20)
_SMALL_ANGLE = 0.5
_COS_TAYLOR = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(9))


class UnicycleUpdate(NamedTuple):
    """One unicycle after one period (what :func:`unicycle_update` returns).

    Attributes:
        x, y: the new position.
        theta: the new heading, wrapped to (−π, π].
        cos_theta, sin_theta: its cosine and sine (angle addition from the integration's
            own sines, equal to ``cos θ``, ``sin θ`` up to round-off), for an observation.
    """

    x: float
    y: float
    theta: float
    cos_theta: float
    sin_theta: float


@numba.njit(cache=True, inline="always")
def _cos_small(y):
    """cos y: its Taylor polynomial to y¹⁶ for |y| ≤ 0.5, else libm. Why: the half-turn of
    a step is small, and the new heading's cosine and sine then follow from the dynamics'
    own sines by angle addition instead of two more libm calls."""
    if abs(y) > _SMALL_ANGLE:
        return math.cos(y)
    z = y * y
    acc = _COS_TAYLOR[8]
    for k in range(7, -1, -1):
        acc = _COS_TAYLOR[k] + z * acc
    return acc


@numba.njit(cache=True, inline="always")
def wrap_heading(a):
    """One angle wrapped to (−π, π] as ``π − ((π − a) mod 2π)``: π and −π map to π."""
    return math.pi - mod_2pi(math.pi - a)


@numba.njit(cache=True, inline="always")
def clip_unicycle(u1, u2, v_max, w_max):
    """One unicycle's inputs clipped to the box ``|u1| ≤ v_max, |u2| ≤ w_max`` (``inf`` =
    no limit); returns ``(u1, u2)``."""
    return min(max(u1, -v_max), v_max), min(max(u2, -w_max), w_max)


@numba.njit(cache=True, inline="always")
def scale_point_velocity(vx, vy, v_max):
    """One velocity scaled down to the speed ``v_max`` (``inf`` = no limit), its direction
    kept; returns ``(vx, vy)``. A zero velocity stays zero (no 0/0)."""
    speed = math.sqrt(vx * vx + vy * vy)
    scale = min(1.0, v_max / max(speed, 1e-300))
    return vx * scale, vy * scale


@numba.njit(cache=True, inline="always")
def point_update(x, y, vx, vy, dt):
    """One point particle, eq. (16), after ``dt`` with the velocity held (exact); returns
    the new ``(x, y)``."""
    return x + dt * vx, y + dt * vy


@numba.njit(cache=True, inline="always")
def unicycle_update(x, y, theta, v, w, dt):
    """One unicycle, eq. (6), after ``dt`` with the inputs ``(v, w)`` held: the exact arc
    ``p + v·dt·sinc(w·dt/2)·(cos, sin)(θ + w·dt/2)``; returns an :class:`UnicycleUpdate`.

    The sinc is evaluated as ``np.sinc(half / π)`` computes it (so the numpy formula of the
    oracle gives the same bits), with a tiny argument for ``w = 0`` instead of 0/0."""
    half = 0.5 * w * dt
    z = math.pi * (half / math.pi)
    if z == 0.0:
        z = _EPS
    sz = math.sin(z)
    chord = v * dt * (sz / z)
    mid = theta + half
    cm = math.cos(mid)
    sm = math.sin(mid)
    # the new heading is mid + z up to round-off (and a whole turn)
    cz = _cos_small(z)
    return UnicycleUpdate(
        x + chord * cm,
        y + chord * sm,
        wrap_heading(theta + w * dt),
        cm * cz - sm * sz,
        sm * cz + cm * sz,
    )


@numba.njit(cache=True)
def _wrap_rows(a, out):
    for q in range(a.shape[0]):
        out[q] = wrap_heading(a[q])


@numba.njit(cache=True)
def _scale_rows(vel, v_max, out):
    for q in range(vel.shape[0]):
        vx, vy = scale_point_velocity(vel[q, 0], vel[q, 1], v_max)
        out[q, 0] = vx
        out[q, 1] = vy


@numba.njit(cache=True)
def _clip_rows(u, v_max, w_max, out):
    for q in range(u.shape[0]):
        v, w = clip_unicycle(u[q, 0], u[q, 1], v_max, w_max)
        out[q, 0] = v
        out[q, 1] = w


@numba.njit(cache=True)
def _point_rows(pos, vel, dt, v_max, out):
    for q in range(pos.shape[0]):
        vx, vy = scale_point_velocity(vel[q, 0], vel[q, 1], v_max)
        x, y = point_update(pos[q, 0], pos[q, 1], vx, vy, dt)
        out[q, 0] = x
        out[q, 1] = y


@numba.njit(cache=True)
def _unicycle_rows(pose, u, dt, v_max, w_max, out):
    for q in range(pose.shape[0]):
        v, w = clip_unicycle(u[q, 0], u[q, 1], v_max, w_max)
        r = unicycle_update(pose[q, 0], pose[q, 1], pose[q, 2], v, w, dt)
        out[q, 0] = r.x
        out[q, 1] = r.y
        out[q, 2] = r.theta


def _rows(arr: NDArray[np.float64], shape: tuple[int, ...]) -> NDArray[np.float64]:
    """``arr`` broadcast to ``shape`` as contiguous rows ``(-1, shape[-1])`` for a kernel."""
    full = np.ascontiguousarray(np.broadcast_to(arr, shape))
    return full.reshape(-1, shape[-1])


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
    out = np.empty(a.shape)
    _wrap_rows(np.ascontiguousarray(a).reshape(-1), out.reshape(-1))
    return out if a.ndim else out[()]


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
    out = np.empty(vel.shape)
    _scale_rows(_rows(vel, vel.shape), vmax, out.reshape(-1, 2))
    return out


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
    out = np.empty(u.shape)
    _clip_rows(_rows(u, u.shape), vmax, wmax, out.reshape(-1, 2))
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
    vel = _as_float_array(vel, "vel")
    if vel.ndim < 1 or vel.shape[-1] != 2:
        raise ValueError(f"vel must have shape (..., 2), got {vel.shape}")
    vmax = _check_limit(v_max, "v_max")
    try:
        shape = np.broadcast_shapes(pos.shape, vel.shape)
    except ValueError as exc:
        raise ValueError(f"vel shape {vel.shape} does not broadcast to pos {pos.shape}") from exc
    out = np.empty(shape)
    _point_rows(_rows(pos, shape), _rows(vel, shape), dt, vmax, out.reshape(-1, 2))
    return out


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
    vmax = _check_limit(v_max, "v_max")
    wmax = _check_limit(w_max, "w_max")
    lead = np.broadcast_shapes(pose.shape[:-1], u.shape[:-1])
    out = np.empty(lead + (3,))
    rows = (_rows(pose, lead + (3,)), _rows(u, lead + (2,)))
    _unicycle_rows(*rows, dt, vmax, wmax, out.reshape(-1, 3))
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
