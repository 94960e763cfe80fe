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
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FrameMotion",
    "FramePose",
    "FormationSchedule",
    "FramedShape",
    "StepPoses",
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


#: the shape of each field of a :class:`FramePose` for T times (``None`` stands for T)
_POSE_SHAPES: dict[str, tuple[int | None, ...]] = {
    "center": (None, 2),
    "angle": (None,),
    "scale": (None,),
    "velocity": (None, 2),
    "angular_rate": (None,),
    "scale_rate": (None,),
}


def _checked_pose(out: Any, t: NDArray[np.float64]) -> FramePose:
    """``pose_fn``'s answer for the times ``t (T,)`` as a :class:`FramePose`, or a
    ``ValueError`` naming the field, the time and the value.

    Why every field and every time: the centre, angle and scale place the target, and the
    rates are fed forward into the observation, so a NaN in any of them (or an array of
    the wrong shape, which numpy would broadcast or fail on far from here) would give NaN
    or quietly wrong observations and rewards.
    """
    n = t.size
    if not isinstance(out, tuple) or len(out) != len(FramePose._fields):
        raise ValueError(
            f"pose_fn must return a FramePose (six arrays: {', '.join(FramePose._fields)}), "
            f"got {type(out).__name__}"
        )
    fields = []
    for name, value in zip(FramePose._fields, out):
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"pose_fn returned a non-numeric {name}: {value!r}") from exc
        want = tuple(n if d is None else d for d in _POSE_SHAPES[name])
        if arr.shape != want:
            raise ValueError(
                f"pose_fn returned {name} of shape {arr.shape} for {n} times, want {want}"
            )
        bad = ~np.isfinite(arr.reshape(n, -1)).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(
                f"pose_fn returned a non-finite {name} {arr[i].tolist()} at t = {t[i]:g} s"
            )
        fields.append(arr)
    pose = FramePose(*fields)
    if not np.all(pose.scale > 0.0):
        i = int(np.argmin(pose.scale))
        raise ValueError(f"pose_fn returned a scale {pose.scale[i]:g} <= 0 at t = {t[i]:g} s")
    return pose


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
            closed = np.asarray(pts + pts[:1])
            repeat = np.nonzero(np.all(closed[1:] == closed[:-1], axis=1))[0]
            if repeat.size:
                # a zero chord has no knot of its own in the spline (and the path closes
                # itself: the last waypoint must not repeat the first)
                i = int(repeat[0])
                j = (i + 1) % len(pts)
                raise ValueError(
                    f"waypoints {i} and {j} are the same point {pts[i]}: give each waypoint "
                    "once (the path closes itself from the last back to the first)"
                )
            set_(self, "waypoints", pts)
        set_(self, "speed", _real("speed", self.speed, nonneg=True))
        if self.waypoints is None and self.speed != 0.0 and self.pose_fn is None:
            # a speed with no path would be ignored: the frame would stay put silently
            raise ValueError(
                f"speed={self.speed:g} needs waypoints (a path to run along), got waypoints=None"
            )
        set_(self, "angle", _real("angle", self.angle))
        set_(self, "rotation_rate", _real("rotation_rate", self.rotation_rate))
        rng = self.scale_range
        if isinstance(rng, (str, bytes)) or not isinstance(rng, Sequence) or len(rng) != 2:
            raise ValueError(f"scale_range must be a pair (low, high), got {rng!r}")
        lo, hi = (_real("scale_range", v, positive=True) for v in rng)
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
            return _checked_pose(self.pose_fn(t), t)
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
        raw = self.switch_times
        if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
            raise ValueError(f"switch_times must be a sequence of seconds, got {raw!r}")
        times = tuple(_real("switch time", t, nonneg=True) for t in raw)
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
            return self._checked_index(self.shape_index(t), t)
        return np.searchsorted(np.asarray(self.switch_times), t + 1e-9, side="right").astype(
            np.int64
        )

    def _checked_index(self, value: Any, t: NDArray[np.float64]) -> NDArray[np.int64]:
        """``shape_index``'s answer for the times ``t (T,)``: integers into :attr:`shapes`,
        or a ``ValueError`` naming the time and the value.

        Why not a cast: ``astype(int)`` would truncate 0.9 to 0 and turn NaN into an
        arbitrary index, a target the schedule never asked for.
        """
        k = np.asarray(value)
        if k.shape != t.shape:
            raise ValueError(
                f"shape_index returned shape {k.shape} for {t.size} times, want {t.shape}"
            )
        if k.dtype == np.bool_ or not np.issubdtype(k.dtype, np.number):
            raise ValueError(f"shape_index must return integers, got dtype {k.dtype}")
        if not np.issubdtype(k.dtype, np.integer):
            kf = k.astype(np.float64)
            bad = ~np.isfinite(kf) | (kf != np.round(kf))
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(
                    f"shape_index returned {kf[i].item()!r} at t = {t[i]:g} s: not an integer "
                    f"index into the {len(self.shapes)} shapes"
                )
            k = kf
        out_of_range = (k < 0) | (k >= len(self.shapes))
        if out_of_range.any():
            i = int(np.argmax(out_of_range))
            raise ValueError(
                f"shape_index returned {k[i].item()!r} at t = {t[i]:g} s, outside the "
                f"{len(self.shapes)} shapes (0..{len(self.shapes) - 1})"
            )
        return k.astype(np.int64)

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


# ---------------------------------------------------------------------- checking a schedule
#: poses evaluated at once when a whole episode is checked: memory stays bounded (a few MB)
#: however long the episode
STEP_CHUNK = 1 << 16

#: points on a shape's curve whose convex hull stands for the curve in the checks below
_HULL_SAMPLES = 4096


def step_times(
    max_cycles: int, dt: float, chunk: int = STEP_CHUNK
) -> Iterator[NDArray[np.float64]]:
    """Every time at which an episode evaluates its schedule, ``k·dt`` for k = 0 ..
    ``max_cycles``, in chunks of at most ``chunk``.

    Why these times: a swarm's clock is its integer step count, and the core evaluates the
    target at ``steps * dt`` only (the reset at k = 0, each step's end up to the
    truncation at ``max_cycles``), so a check over them is exact for the episode, however
    fast the motion; the chunks keep its memory independent of the episode's length.
    The values are bit for bit those of the core (a float64 step count times dt).
    """
    for k0 in range(0, int(max_cycles) + 1, chunk):
        k1 = min(k0 + chunk, int(max_cycles) + 1)
        yield np.arange(k0, k1, dtype=np.float64) * dt


#: steps per chunk of :class:`StepPoses`
POSE_CHUNK = 1024


class StepPoses:
    """A schedule's target index and frame pose at every step k (time ``k·dt``),
    evaluated once per chunk of :data:`POSE_CHUNK` steps and kept.

    Why: a swarm's clock is its integer step count (see :func:`step_times`), so its target
    at a step is a function of k alone. Evaluating the schedule's splines at every step
    was 40 % of a ``Moving-v1`` PettingZoo step; a lookup is a gather. The values are those
    of :meth:`FormationSchedule.pose_at` and :meth:`~FormationSchedule.index_at` at
    ``k·dt``, bit for bit, for schedules whose pose and index are functions of each time
    on its own (the library's are; a custom ``pose_fn`` or ``shape_index`` must be too).

    Args:
        schedule: the schedule.
        dt: the control period.
        keep: chunks kept at most (the oldest is dropped first).
    """

    def __init__(self, schedule: FormationSchedule, dt: float, keep: int = 8) -> None:
        self.schedule = schedule
        self.dt = float(dt)
        self.keep = int(keep)
        self._chunks: dict[int, tuple[FramePose, NDArray[np.int64], NDArray[np.float64]]] = {}

    def _chunk(self, c: int) -> tuple[FramePose, NDArray[np.int64], NDArray[np.float64]]:
        got = self._chunks.get(c)
        if got is None:
            if len(self._chunks) >= self.keep:
                self._chunks.pop(next(iter(self._chunks)))
            tau = np.arange(c * POSE_CHUNK, (c + 1) * POSE_CHUNK, dtype=np.float64) * self.dt
            pose = self.schedule.pose_at(tau)
            # the frame as the fused step reads it: (cx, cy, cos φ, sin φ, s)
            frame = np.stack([pose.center[:, 0], pose.center[:, 1], np.cos(pose.angle),
                              np.sin(pose.angle), pose.scale], axis=1)  # fmt: skip
            got = (pose, self.schedule.index_at(tau), frame)
            self._chunks[c] = got
        return got

    def at(self, steps: ArrayLike) -> tuple[FramePose, NDArray[np.int64], NDArray[np.float64]]:
        """For ``steps (B,)``: the frame poses (each field ``(B, ...)``), the target
        indices ``(B,)`` and the frames ``(B, 5)`` as (cx, cy, cos φ, sin φ, s)."""
        k = np.asarray(steps, dtype=np.int64).reshape(-1)
        c = k // POSE_CHUNK
        first = int(c[0])
        if bool(np.all(c == first)):  # a batch in lockstep, or within one chunk
            pose, index, frame = self._chunk(first)
            r = k - first * POSE_CHUNK
            return pose.take(r), index[r], frame[r]
        chunks = np.unique(c)
        parts = [self._chunk(int(ci)) for ci in chunks]
        flat = np.searchsorted(chunks, c) * POSE_CHUNK + (k - c * POSE_CHUNK)
        pose = FramePose(*(np.concatenate([p[0][f] for p in parts]) for f in range(6)))
        index = np.concatenate([p[1] for p in parts])
        frame = np.concatenate([p[2] for p in parts])
        return pose.take(flat), index[flat], frame[flat]


class CurveHull(NamedTuple):
    """The convex hull of a shape's curve, for exact extreme values under any frame pose.

    Why a hull: the quantities the schedule is checked on (a coordinate of a curve point,
    the speed of a material point ``|ċ + (ṡ·I + s·φ̇·J)·R(φ)·p|``) are convex in the
    shape-frame point p, so their largest value over the curve is taken at a vertex of the
    hull of its samples; a vertex is found by a binary search over the edge normals, so a
    pose costs O(log V) instead of one evaluation per curve point.

    Attributes:
        vertices: ``(V, 2)`` counter-clockwise, in the shape's frame.
        normal_angles: ``(V,)`` the outward normal angle of edge i (vertex i to i + 1),
            increasing from ``normal_angles[0]`` over one turn.
        radius: the largest ``|p|`` on the curve samples.
        slack: how far the curve can get beyond its samples in any direction (half the
            largest arc between two samples, in the shape's units): every bound below
            adds ``s·slack``.
    """

    vertices: NDArray[np.float64]
    normal_angles: NDArray[np.float64]
    radius: float
    slack: float


def curve_hull(shape: Any, n: int = _HULL_SAMPLES) -> CurveHull:
    """The :class:`CurveHull` of ``shape``'s curve sampled at ``n`` equal parameter steps.

    A linear function of the point is 1-Lipschitz along the arc, so its largest value on
    the curve exceeds that on the samples by at most half the longest arc between two
    samples (:attr:`CurveHull.slack`): the bounds are exact to that.
    """
    from scipy.spatial import ConvexHull

    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    pts = np.asarray(shape.efd(theta), dtype=np.float64)
    try:
        arc = np.asarray(shape.arc_length(theta), dtype=np.float64)
        gaps = np.diff(np.concatenate([arc, [float(shape.perimeter)]]))
        longest = float(np.max(np.mod(gaps, float(shape.perimeter))))
    except AttributeError:  # a shape without an arc table: the chords, a close lower bound
        longest = 1.01 * float(np.max(np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1)))
    v = pts[ConvexHull(pts).vertices]  # counter-clockwise in 2-D
    edge = np.roll(v, -1, axis=0) - v
    normal = np.arctan2(edge[:, 1], edge[:, 0]) - 0.5 * np.pi
    normal = normal[0] + np.mod(normal - normal[0], 2.0 * np.pi)
    normal[1:] = np.maximum.accumulate(normal[1:])  # rounding only: one turn, increasing
    radius = float(np.max(np.linalg.norm(pts, axis=1)))
    return CurveHull(v, normal, radius, 0.5 * longest)


def support(hull: CurveHull, alpha: NDArray[np.float64]) -> NDArray[np.float64]:
    """``max_p p·(cos α, sin α)`` over the hull's vertices, for angles ``alpha (...)``.

    Vertex i is the farthest in the directions between the normals of edges i − 1 and i;
    its neighbours are evaluated too, so rounding at an edge normal cannot pick a wrong
    vertex (the true one is among the three).
    """
    g = hull.normal_angles
    a = g[0] + np.mod(alpha - g[0], 2.0 * np.pi)
    i = np.searchsorted(g, a, side="left")
    v = hull.vertices
    n = len(v)
    c, s = np.cos(alpha), np.sin(alpha)
    best = np.full(np.shape(alpha), -np.inf)
    for d in (-1, 0, 1):
        p = v[(i + d) % n]
        best = np.maximum(best, p[..., 0] * c + p[..., 1] * s)
    return best


def curve_reach(hull: CurveHull, pose: FramePose) -> NDArray[np.float64]:
    """``max |x|_∞`` over the framed curve ``c + s·R(φ)·p`` at each pose, ``(T,)``.

    The largest coordinate in the direction u is ``u·c + s·h(R(φ)ᵀu)`` with h the
    support function of the curve, for u = ±e_x, ±e_y (R(φ)ᵀu has the angle β − φ).
    Exact for the curve to within ``s·slack``, which is added: never an underestimate.
    """
    best = np.full(pose.scale.shape, -np.inf)
    for beta, coord, sign in ((0.0, 0, 1.0), (0.5, 1, 1.0), (1.0, 0, -1.0), (1.5, 1, -1.0)):
        h = support(hull, beta * np.pi - pose.angle)
        best = np.maximum(best, sign * pose.center[:, coord] + pose.scale * h)
    return best + pose.scale * hull.slack


def curve_speed(hull: CurveHull, pose: FramePose, limit: float) -> NDArray[np.float64]:
    """The largest speed of a material point of the framed curve at each pose, ``(T,)``:
    ``max_p |ċ + (ṡ·I + s·φ̇·J)·R(φ)·p|``, the ``frame_velocity`` observation at the curve
    (never an underestimate: ``slack`` times the linear part's norm is added).

    The triangle inequality ``|ċ| + k·radius`` (k = |ṡ·I + s·φ̇·J|) bounds it cheaply; the
    poses where that bound exceeds ``limit`` are evaluated exactly over the hull's
    vertices, so the answer is exact wherever it matters and O(1) a pose elsewhere.
    """
    k = np.hypot(pose.scale_rate, pose.scale * pose.angular_rate)
    out = np.hypot(pose.velocity[:, 0], pose.velocity[:, 1]) + k * (hull.radius + hull.slack)
    v = hull.vertices
    rows = np.nonzero(out > limit)[0]
    for j0 in range(0, rows.size, 256):  # (256, V) at a time: bounded memory
        j = rows[j0 : j0 + 256]
        c, s = np.cos(pose.angle[j])[:, None], np.sin(pose.angle[j])[:, None]
        x = c * v[None, :, 0] - s * v[None, :, 1]  # R(φ)·p
        y = s * v[None, :, 0] + c * v[None, :, 1]
        ds, w = pose.scale_rate[j, None], (pose.scale * pose.angular_rate)[j, None]
        vx = pose.velocity[j, 0, None] + ds * x - w * y
        vy = pose.velocity[j, 1, None] + ds * y + w * x
        out[j] = np.max(np.hypot(vx, vy), axis=1) + k[j] * hull.slack
    return out
