"""Dynamic formations: a schedule of target shapes and a moving, turning, scaling frame.

A :class:`FormationSchedule` in a task's config (``TaskConfig.schedule``) makes the target
change over an episode:

* **switching** — ``shapes`` lists the targets and ``switch_times`` when each takes over
  from the one before (or ``shape_index``, a callable time → index into ``shapes``);
* **rigid motion and scaling** — ``motion`` (:class:`FrameMotion`) gives the shape frame's
  pose over time: translation c(t), rotation φ(t), scale s(t), as a closed path of
  waypoints run at a speed limit, a constant turn rate and a sinusoidal scale, or as a
  callable ``t -> FramePose``.

The target at time t is the shape's curve mapped by its frame, x ↦ c + s·R(φ)·x; its IP
follows exactly without a refit, ``F_t(x) = F(R(φ)ᵀ(x − c)/s)`` (:class:`FramedShape`).
Every shape is built once, when the environment is made; nothing is fitted in a step.

Everything here is a pure function of the time, so two environments of one schedule see
the same targets (the schedule draws no random numbers). Callables must be module-level
functions for the environments to pickle.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FrameMotion",
    "FramePose",
    "FormationSchedule",
    "FramedShape",
    "closed_path",
]


class FramePose(NamedTuple):
    """The shape frame's pose and its rate at some times (arrays of one leading shape T).

    Attributes:
        center: ``(T, 2)`` translation c.
        angle: ``(T,)`` rotation φ (radians, counter-clockwise).
        scale: ``(T,)`` scale s > 0.
        velocity: ``(T, 2)`` ċ.
        angular_rate: ``(T,)`` φ̇.
        scale_rate: ``(T,)`` ṡ.
    """

    center: NDArray[np.float64]
    angle: NDArray[np.float64]
    scale: NDArray[np.float64]
    velocity: NDArray[np.float64]
    angular_rate: NDArray[np.float64]
    scale_rate: NDArray[np.float64]

    def take(self, index: Any) -> FramePose:
        """The poses at ``index`` (any numpy index into the leading axis)."""
        return FramePose(*(np.asarray(a)[index] for a in self))


def identity_pose(n: int) -> FramePose:
    """``n`` copies of the identity frame at rest."""
    return FramePose(
        np.zeros((n, 2)), np.zeros(n), np.ones(n), np.zeros((n, 2)), np.zeros(n), np.zeros(n)
    )


class _ClosedPath(NamedTuple):
    """A closed periodic cubic spline through waypoints, tabulated by arc length."""

    spline: Any  # scipy CubicSpline, periodic, parameter u in [0, U]
    u_of_s: Any  # scipy CubicSpline: the parameter at an arc length, 0 .. length
    length: float


_PATH_SAMPLES = 4096


def closed_path(waypoints: ArrayLike) -> _ClosedPath:
    """The smooth closed path through ``waypoints`` (periodic cubic spline, chord-length
    knots), with an arc-length table so that it can be run at a constant speed.

    Why a spline: a polygon's corners would make the frame's velocity jump, which no
    unicycle can follow; the periodic spline is C² everywhere.
    """
    from scipy.interpolate import CubicSpline

    pts = np.asarray(waypoints, dtype=np.float64)
    closed = np.concatenate([pts, pts[:1]], axis=0)
    chords = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    knots = np.concatenate([[0.0], np.cumsum(chords)])
    spline = CubicSpline(knots, closed, bc_type="periodic")
    u = np.linspace(0.0, knots[-1], _PATH_SAMPLES + 1)
    speed = np.linalg.norm(spline(u, 1), axis=1)
    # trapezoid rule on a fine grid: accurate to ~1e-7 of the length for these paths
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
    # a smooth inverse, so that the centre's exact time derivative is the velocity
    return _ClosedPath(spline, CubicSpline(s, u), float(s[-1]))


def _check_pairs(name: str, value: Any) -> tuple[tuple[float, float], ...]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be (x, y) pairs, got {value!r}") from exc
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (x, y) pairs, got {value!r}")
    return tuple((float(x), float(y)) for x, y in arr)


def _real(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0.0) or (nonneg and v < 0.0):
        want = "> 0" if positive else ">= 0" if nonneg else "finite"
        raise ValueError(f"{name} must be finite and {want}, got {value!r}")
    return v


@dataclass(frozen=True)
class FrameMotion:
    """The pose of the shape frame over time.

    Attributes:
        waypoints: a closed path for the translation c(t), run from the first waypoint
            counter-clockwise through the others at ``speed`` (a smooth periodic spline
            through them, :func:`closed_path`); ``None`` keeps c = (0, 0).
        speed: the frame's speed along the path (units/s), its velocity limit.
        angle: φ(0), radians.
        rotation_rate: φ̇, rad/s (constant).
        scale_range: ``(low, high)``: s(t) oscillates between them,
            ``s = mid + amp·sin(2π t / scale_period)``, starting at the middle and growing;
            equal values keep the scale constant.
        scale_period: the period of the scale's oscillation in seconds.
        pose_fn: a callable ``times (T,) -> FramePose`` instead of all of the above (for
            any other motion; it must return exact rates, they are fed forward).
    """

    waypoints: tuple[tuple[float, float], ...] | None = None
    speed: float = 0.0
    angle: float = 0.0
    rotation_rate: float = 0.0
    scale_range: tuple[float, float] = (1.0, 1.0)
    scale_period: float = 1.0
    pose_fn: Callable[[NDArray[np.float64]], FramePose] | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.pose_fn is not None and not callable(self.pose_fn):
            raise ValueError("pose_fn must be a callable times -> FramePose")
        if self.waypoints is not None:
            pts = _check_pairs("waypoints", self.waypoints)
            if len(pts) < 3:
                raise ValueError(f"a closed path needs at least 3 waypoints, got {len(pts)}")
            set_(self, "waypoints", pts)
        set_(self, "speed", _real("speed", self.speed, nonneg=True))
        set_(self, "angle", _real("angle", self.angle))
        set_(self, "rotation_rate", _real("rotation_rate", self.rotation_rate))
        lo, hi = (_real("scale_range", v, positive=True) for v in self.scale_range)
        if lo > hi:
            raise ValueError(f"scale_range must be (low, high) with low <= high, got {(lo, hi)}")
        set_(self, "scale_range", (lo, hi))
        set_(self, "scale_period", _real("scale_period", self.scale_period, positive=True))

    def _path(self) -> _ClosedPath | None:
        if self.waypoints is None:
            return None
        cached = self.__dict__.get("_path_cache")
        if cached is None:
            cached = closed_path(self.waypoints)
            object.__setattr__(self, "_path_cache", cached)
        return cached

    def pose(self, times: ArrayLike) -> FramePose:
        """The frame's pose and rates at ``times`` (seconds), each ``(T, ...)``."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if self.pose_fn is not None:
            out = FramePose(*(np.asarray(a, dtype=np.float64) for a in self.pose_fn(t)))
            if out.center.shape != (t.size, 2) or out.scale.shape != (t.size,):
                raise ValueError(
                    f"pose_fn must return centers (T, 2) and angles/scales (T,) for T = "
                    f"{t.size} times, got centers {out.center.shape}, scales {out.scale.shape}"
                )
            if not np.all(out.scale > 0):
                raise ValueError(f"pose_fn returned a scale <= 0: {out.scale.min():g}")
            return out
        n = t.size
        path = self._path()
        if path is None or self.speed == 0.0:
            center = np.zeros((n, 2))
            if path is not None:
                center[:] = path.spline(0.0)
            velocity = np.zeros((n, 2))
        else:
            s = np.mod(self.speed * t, path.length)
            u = path.u_of_s(s)
            center = path.spline(u)
            velocity = path.spline(u, 1) * (self.speed * path.u_of_s(s, 1))[:, None]
        angle = self.angle + self.rotation_rate * t
        lo, hi = self.scale_range
        mid, amp = 0.5 * (lo + hi), 0.5 * (hi - lo)
        w = 2.0 * math.pi / self.scale_period
        if amp == 0.0:
            scale, scale_rate = np.full(n, mid), np.zeros(n)
        else:
            scale, scale_rate = mid + amp * np.sin(w * t), amp * w * np.cos(w * t)
        return FramePose(center, angle, scale, velocity, np.full(n, self.rotation_rate),
                         scale_rate)  # fmt: skip


@dataclass(frozen=True)
class FormationSchedule:
    """The targets of a dynamic formation task.

    Attributes:
        shapes: the target shapes (library names, file paths or ``Shape`` objects); the
            first is the target at t = 0. They are all built when the environment is made.
        switch_times: seconds at which ``shapes[k + 1]`` takes over from ``shapes[k]``,
            increasing, one fewer than ``shapes`` (ignored with ``shape_index``).
        shape_index: a callable ``times (T,) -> (T,) int`` into ``shapes`` instead of
            ``switch_times``.
        motion: the frame's pose over time, or ``None`` for a frame at rest.
    """

    shapes: tuple[Any, ...] = ("star",)
    switch_times: tuple[float, ...] = ()
    shape_index: Callable[[NDArray[np.float64]], NDArray[np.integer]] | None = None
    motion: FrameMotion | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        shapes = self.shapes
        if isinstance(shapes, (str, bytes)) or not isinstance(shapes, Sequence):
            shapes = (shapes,)
        if len(shapes) == 0:
            raise ValueError("a schedule needs at least one shape")
        set_(self, "shapes", tuple(shapes))
        if self.shape_index is not None and not callable(self.shape_index):
            raise ValueError("shape_index must be a callable times -> index into shapes")
        times = tuple(_real("switch time", t, nonneg=True) for t in self.switch_times)
        if self.shape_index is None and len(times) != len(shapes) - 1:
            raise ValueError(
                f"{len(shapes)} shapes need {len(shapes) - 1} switch times, got {len(times)}"
            )
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"switch_times must increase strictly, got {times}")
        set_(self, "switch_times", times)
        if self.motion is not None and not isinstance(self.motion, FrameMotion):
            raise ValueError(f"motion must be a FrameMotion, got {type(self.motion).__name__}")

    @classmethod
    def from_pairs(
        cls, first: Any, switches: Sequence[tuple[float, Any]], motion: FrameMotion | None = None
    ) -> FormationSchedule:
        """A switching schedule from the first shape and ``(time, shape)`` pairs."""
        return cls(
            shapes=(first, *(s for _, s in switches)),
            switch_times=tuple(t for t, _ in switches),
            motion=motion,
        )

    @property
    def is_static(self) -> bool:
        """One shape and a frame at rest: the static task of that shape."""
        return len(self.shapes) == 1 and self.shape_index is None and self.motion is None

    @property
    def moves(self) -> bool:
        """The frame has a motion (its velocity is an observation)."""
        return self.motion is not None

    def index_at(self, times: ArrayLike) -> NDArray[np.int64]:
        """The index into :attr:`shapes` of the target at ``times`` (seconds), ``(T,)``.

        A switch at time τ applies from the first sample at τ on (to within 1e-9 s, so that
        k·dt lands on its side whatever the rounding of the product).
        """
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if self.shape_index is not None:
            k = np.asarray(self.shape_index(t)).astype(np.int64).reshape(t.shape)
            if k.size and (k.min() < 0 or k.max() >= len(self.shapes)):
                raise ValueError(
                    f"shape_index returned {int(k.min())}..{int(k.max())}, outside the "
                    f"{len(self.shapes)} shapes"
                )
            return k
        return np.searchsorted(np.asarray(self.switch_times), t + 1e-9, side="right").astype(
            np.int64
        )

    def pose_at(self, times: ArrayLike) -> FramePose:
        """The frame's pose and rates at ``times`` (identity at rest without a motion)."""
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if self.motion is None:
            return identity_pose(t.size)
        return self.motion.pose(t)


class FramedShape:
    """A :class:`~formation_env.shapes.Shape` seen through a frame pose, in world units.

    The curve is ``x ↦ c + s·R(φ)·x`` of the shape's; the IP is ``F_t(x) = F(q)`` with
    ``q = R(φ)ᵀ(x − c)/s`` (no refit), its gradient ``∇F_t(x) = R(φ)·∇F(q)/s`` by the chain
    rule, and the closest point the shape's closest point of q, mapped back (distances
    scale by s). The EFD parameter θ is the shape's own, so a parameter found on one
    frame pose stays on the same material point of the curve as the frame moves.

    The pose arrays broadcast against the inputs' leading axes: a scalar pose (the
    controller, all swarms at one time) or ``(B, 1)`` poses for ``(B, N, ...)`` inputs
    (the core, one pose per swarm).

    Args:
        shape: the shape in its own frame.
        center: c, ``(..., 2)``.
        angle: φ, ``(...)``.
        scale: s, ``(...)``.
        velocity: ċ (for :meth:`frame_velocity`).
        angular_rate: φ̇.
        scale_rate: ṡ.
    """

    def __init__(
        self,
        shape: Any,
        center: ArrayLike,
        angle: ArrayLike,
        scale: ArrayLike,
        velocity: ArrayLike = (0.0, 0.0),
        angular_rate: ArrayLike = 0.0,
        scale_rate: ArrayLike = 0.0,
    ) -> None:
        self.base = shape
        self.c = np.asarray(center, dtype=np.float64)
        self.angle = np.asarray(angle, dtype=np.float64)
        self.s = np.asarray(scale, dtype=np.float64)
        self.cos = np.cos(self.angle)
        self.sin = np.sin(self.angle)
        self.v = np.asarray(velocity, dtype=np.float64)
        self.w = np.asarray(angular_rate, dtype=np.float64)
        self.ds = np.asarray(scale_rate, dtype=np.float64)
        self.name = getattr(shape, "name", "shape")

    @classmethod
    def at(cls, shape: Any, pose: FramePose, index: int = 0) -> FramedShape:
        """The shape under the ``index``-th pose of ``pose`` (scalar pose)."""
        p = pose.take(index)
        return cls(shape, *p)

    # ------------------------------------------------------------------ maps
    def to_shape_frame(self, xy: ArrayLike) -> NDArray[np.float64]:
        """World points ``(..., 2)`` -> the shape's frame, ``R(φ)ᵀ(x − c)/s``."""
        p = np.asarray(xy, dtype=np.float64)
        dx = p[..., 0] - self.c[..., 0]
        dy = p[..., 1] - self.c[..., 1]
        return np.stack(
            [(self.cos * dx + self.sin * dy) / self.s, (self.cos * dy - self.sin * dx) / self.s],
            axis=-1,
        )

    def _rotate_scale(self, v: NDArray[np.float64], factor: Any) -> NDArray[np.float64]:
        x, y = v[..., 0], v[..., 1]
        return np.stack(
            [(self.cos * x - self.sin * y) * factor, (self.sin * x + self.cos * y) * factor],
            axis=-1,
        )

    def to_world(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Shape-frame points ``(..., 2)`` -> world, ``c + s·R(φ)·x``."""
        w = self._rotate_scale(np.asarray(xy, dtype=np.float64), self.s)
        return np.stack([self.c[..., 0] + w[..., 0], self.c[..., 1] + w[..., 1]], axis=-1)

    # ------------------------------------------------------------------ Shape API
    @property
    def center(self) -> NDArray[np.float64]:
        return self.to_world(np.asarray(self.base.center, dtype=np.float64))

    @property
    def size(self) -> Any:
        """s times the shape's size: the length scale of the IP's normalisation."""
        return self.s * float(self.base.size)

    @property
    def perimeter(self) -> Any:
        return self.s * float(self.base.perimeter)

    def ip_and_gradient(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        F, G = self.base.ip_and_gradient(self.to_shape_frame(xy))
        return F, self._rotate_scale(np.asarray(G, dtype=np.float64), 1.0 / self.s)

    def ip(self, xy: ArrayLike) -> NDArray[np.float64]:
        return self.ip_and_gradient(xy)[0]

    def ip_gradient(self, xy: ArrayLike) -> NDArray[np.float64]:
        return self.ip_and_gradient(xy)[1]

    def closest(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        theta, dist = self.base.closest(self.to_shape_frame(xy))
        return theta, np.asarray(dist, dtype=np.float64) * self.s

    def efd(self, theta: ArrayLike) -> NDArray[np.float64]:
        return self.to_world(self.base.efd(theta))

    def efd_derivative(self, theta: ArrayLike, order: int = 1) -> NDArray[np.float64]:
        return self._rotate_scale(np.asarray(self.base.efd_derivative(theta, order)), self.s)

    def arc_length(self, theta: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(self.base.arc_length(theta), dtype=np.float64) * self.s

    def sample(self, n: int) -> NDArray[np.float64]:
        return self.to_world(self.base.sample(n))

    # ------------------------------------------------------------------ motion
    def frame_velocity(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Velocity of the frame's material point at world points ``xy (..., 2)``:
        ``ċ + φ̇·J(x − c) + (ṡ/s)(x − c)`` with J the quarter turn."""
        p = np.asarray(xy, dtype=np.float64)
        dx = p[..., 0] - self.c[..., 0]
        dy = p[..., 1] - self.c[..., 1]
        k = self.ds / self.s
        return np.stack(
            [self.v[..., 0] - self.w * dy + k * dx, self.v[..., 1] + self.w * dx + k * dy],
            axis=-1,
        )
