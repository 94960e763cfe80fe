"""The Robotarium as a task profile: its arena, robots and clock as a :class:`TaskConfig`.

The Robotarium (Georgia Tech) runs GRITSbots, differential-drive unicycles, through the
``rps`` Python API (PyPI ``robotarium-python-simulator``). Its constants are attributes
set in ``RobotariumABC.__init__`` of ``rps/robotarium_abc.py``, which the Robotarium
forbids changing ("THIS FILE SHOULD NEVER BE MODIFIED OR SUBMITTED"):

==========================  ===========================================  ==============
attribute                   value                                        here
==========================  ===========================================  ==============
``boundaries``              ``[-1.6, -1, 3.2, 2]`` (x, y, width, height)  ``boundaries``
``time_step``               0.033 s                                      ``time_step``
``robot_diameter``          0.11 m                                       ``robot_diameter``
``wheel_radius``            0.016 m                                      ``wheel_radius``
``base_length``             0.105 m                                      ``base_length``
``max_linear_velocity``     0.2 m/s                                      ``max_linear_velocity``
``max_angular_velocity``    ``2·(wheel_radius/robot_diameter)·``          ``max_angular_velocity``
                            ``(max_linear_velocity/wheel_radius)``
                            ≈ 3.636 rad/s
``max_wheel_velocity``      ``max_linear_velocity/wheel_radius`` = 12.5   ``max_wheel_velocity``
number of robots            at most 50 (the ``number_of_robots`` assert)  ``max_robots``
==========================  ===========================================  ==============

The numbers are written out here (the library does not depend on rps);
:meth:`RobotariumProfile.from_rps` reads them from an installed rps, and the tests hold the
two equal (``tests/test_robotarium_profile.py``).

How the rectangle is honoured: our arena is the square ``[−A, A]²``; the profile takes
the square inscribed in the Robotarium's 3.2 × 2 m rectangle (A = 1 m, both centred at
the origin), scales the task's shape into ``[−(A − margin), A − margin]²`` and draws the
start poses inside the square. The rectangle itself is enforced by rps's barrier
certificate with boundary in the exported experiment, and ``--check`` counts rps's own
boundary errors.

Spacing and sensing: on the formation tasks the controller's springs push only below
their rest length ``d_des`` (the ring law does the spacing), so ``d_des`` is the
controller's own keep-out distance: 0.2 m, 1.8 robot diameters, just above the distance
where rps's barrier certificate starts to act (about 0.185 m with the export's gain), so
the springs, not the barrier, part two robots first. The sensing radius, and with it the
springs' cut-off, is 1.5·d_des = 0.3 m (the least a task accepts), below the arc gap of
12 robots on the ellipse (0.34 m): in phase 1 a stretched spring pulls a robot towards its
neighbours, and with a cut-off above the gap, a robot near the curve was held off it by
the pull of a neighbour already on it (measured: a 12-robot star that never formed with a
0.75 m cut-off). Twelve robots fit on the star (arc gap 0.44 m) and the ellipse.

The combined limit: a GRITSbot's wheels, not its (v, ω) box, bound it. rps reports an
actuator error whenever ``|v| + base_length·|ω|/2 > max_linear_velocity``, so full speed
and any turn together are already too much. The task config holds the box
(``v_max``, ``w_max``); the export scales each command into the wheel limit
(:func:`formation_env.robotarium.portable.limit_wheels`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation_env.task.task_config import TaskConfig

__all__ = [
    "ROBOTARIUM",
    "RobotariumProfile",
    "robotarium_shape",
    "robotarium_task_config",
    "initial_poses",
    "controller_overrides",
]


@dataclass(frozen=True)
class RobotariumProfile:
    """The Robotarium's constants (``rps/robotarium_abc.py``, ``RobotariumABC.__init__``).

    Attributes:
        boundaries: ``(x, y, width, height)`` of the arena, metres (``boundaries``).
        time_step: the control period, seconds (``time_step``).
        robot_diameter: metres (``robot_diameter``); two robots whose centres are this
            close or closer count as a collision (``_validate``).
        wheel_radius: metres (``wheel_radius``).
        base_length: wheel base, metres (``base_length``).
        max_linear_velocity: m/s (``max_linear_velocity``).
        max_robots: most robots of one experiment (the assert on ``number_of_robots``).
        margin: distance kept between the shape's bounding box and the square arena (ours).
        d_des: the controller's spring length, metres (ours, see the module docstring).
        sensing_factor: the sensing radius in units of ``d_des`` (ours: 1.5, the least a
            task accepts, see the module docstring).
        start_separation: smallest distance between two start positions (ours: rps's
            barrier keeps projected points 0.17 m apart, so starts are farther).
        barrier_gain: gain of rps's unicycle barrier certificate in the export (ours;
            rps's default is 100). The certificate bounds the closing speed of two robots
            by ``gain·h³ / (2d)`` with ``h = d² − 0.17²`` in m², so at 100 two robots 0.3 m
            apart may close at 0.04 m/s only; robots converging onto the curve then stall
            in pairs (measured: no formation on the star or the ellipse with 6 or 12
            robots). At 1e4 it acts below about 0.22 m, above ``d_des``, and blocked a
            robot landing behind one on the curve (1 run in 12 stalled); at 1e5 it acts
            below about 0.185 m and still keeps every pair out of collision and every
            robot inside the boundary (12 runs of 12 formed).
        barrier_safety_radius: rps's unicycle safety radius (its default and minimum, 0.12 m).
    """

    boundaries: tuple[float, float, float, float] = (-1.6, -1.0, 3.2, 2.0)
    time_step: float = 0.033
    robot_diameter: float = 0.11
    wheel_radius: float = 0.016
    base_length: float = 0.105
    max_linear_velocity: float = 0.2
    max_robots: int = 50
    margin: float = 0.2
    d_des: float = 0.2
    sensing_factor: float = 1.5
    start_separation: float = 0.3
    barrier_gain: float = 1e5
    barrier_safety_radius: float = 0.12

    @classmethod
    def from_rps(cls, **ours: Any) -> RobotariumProfile:
        """The profile with rps's constants read from an installed rps (``ours`` sets the
        fields that are this project's choices: margin, spacing, barrier).

        Why: the written-out defaults are checked against rps by the tests; this reads
        them where rps is at hand, e.g. after an rps release changes one.

        Raises:
            ImportError: rps (or its cvxopt) is not installed.
        """
        import rps.robotarium as robotarium

        r = robotarium.Robotarium(
            number_of_robots=1, show_figure=False, initial_conditions=np.zeros((3, 1))
        )
        x, y, w, h = (float(v) for v in r.boundaries)
        profile = cls(
            boundaries=(x, y, w, h),
            time_step=float(r.time_step),
            robot_diameter=float(r.robot_diameter),
            wheel_radius=float(r.wheel_radius),
            base_length=float(r.base_length),
            max_linear_velocity=float(r.max_linear_velocity),
            **ours,
        )
        if not math.isclose(profile.max_angular_velocity, float(r.max_angular_velocity)):
            raise ValueError("rps's max_angular_velocity no longer follows its wheel formula")
        return profile

    @property
    def max_angular_velocity(self) -> float:
        """rad/s, rps's ``2·(wheel_radius/robot_diameter)·(max_linear_velocity/wheel_radius)``."""
        return (
            2.0
            * (self.wheel_radius / self.robot_diameter)
            * (self.max_linear_velocity / self.wheel_radius)
        )

    @property
    def max_wheel_velocity(self) -> float:
        """rad/s of a wheel, rps's ``max_linear_velocity / wheel_radius``."""
        return self.max_linear_velocity / self.wheel_radius

    @property
    def robot_radius(self) -> float:
        """Half the diameter (rps's ``robot_radius``)."""
        return self.robot_diameter / 2.0

    @property
    def arena_half_size(self) -> float:
        """A of the square ``[−A, A]²`` inscribed in the rectangle (both centred at 0)."""
        x, y, w, h = self.boundaries
        if not (
            math.isclose(x + w / 2, 0.0, abs_tol=1e-12)
            and math.isclose(y + h / 2, 0.0, abs_tol=1e-12)
        ):
            raise ValueError(f"the arena {self.boundaries} is not centred at the origin")
        return min(w, h) / 2.0

    @property
    def sensing_radius(self) -> float:
        """``sensing_factor · d_des``: the sensor, and so the springs' cut-off."""
        return self.sensing_factor * self.d_des


#: the Robotarium as ``rps`` describes it
ROBOTARIUM = RobotariumProfile()


def robotarium_shape(shape: Any, profile: RobotariumProfile = ROBOTARIUM) -> Any:
    """``shape`` centred at the origin and scaled into the square with the profile's margin.

    The largest half-extent of the curve's bounding box becomes ``A − margin``; the aspect
    ratio is kept.
    """
    from formation_env.shapes import Shape

    half = 0.5 * float(np.max(np.ptp(shape.sample(4096), axis=0)))
    s = (profile.arena_half_size - profile.margin) / half
    cx, cy = (float(v) for v in shape.center)
    return Shape.from_efd(
        (shape.a0 - cx) * s,
        (shape.c0 - cy) * s,
        np.asarray(shape.coeffs) * s,
        name=f"{shape.name}@robotarium",
    )


def robotarium_task_config(
    task: str, n_robots: int | None = None, profile: RobotariumProfile = ROBOTARIUM
) -> TaskConfig:
    """The registered task ``task`` under the Robotarium profile.

    Args:
        task: a registered task name or id (``Star6-v2``, ``ellipse5_v2``, ...).
        n_robots: swarm size (default: the task's); at most ``profile.max_robots``.
        profile: the constants to use.

    Returns:
        The task's config with the Robotarium's limits, clock, robot size, the square
        arena, the shape scaled into it and spacing and sensing of the profile.

    Raises:
        ValueError: an unknown task; a task with a schedule, a random shape or point robots
            (the Robotarium runs one fixed curve with unicycles); a bad swarm size.
    """
    from formation_env.core.sim import resolve_shape
    from formation_env.task.registry import get_task

    spec = get_task(task)
    kw = dict(spec.env_kwargs)
    if kw.get("schedule") is not None:
        raise ValueError(f"task {spec.name!r} has a moving or switching target; not supported")
    if kw.get("shape_sampler") is not None:
        raise ValueError(f"task {spec.name!r} draws a new shape every episode; not supported")
    if kw.get("dynamics", "unicycle") != "unicycle":
        raise ValueError(f"task {spec.name!r} has point robots; the Robotarium runs unicycles")
    n = int(kw.get("n_robots", 6)) if n_robots is None else n_robots
    if (
        isinstance(n, bool)
        or not isinstance(n, (int, np.integer))
        or not 1 <= n <= profile.max_robots
    ):
        raise ValueError(f"n_robots must be an integer in 1..{profile.max_robots}, got {n!r}")
    shape = robotarium_shape(resolve_shape(kw.get("shape", "star")), profile)
    a = profile.arena_half_size
    inner = a - profile.margin / 2.0
    return TaskConfig.from_kwargs(
        task=spec.name,
        shape=shape,
        n_robots=int(n),
        v_max=profile.max_linear_velocity,
        w_max=profile.max_angular_velocity,
        dt=profile.time_step,
        robot_radius=profile.robot_radius,
        arena_half_size=a,
        d_des=profile.d_des,
        sensing_radius=profile.sensing_radius,
        spawn_low=(-inner, -inner),
        spawn_high=(inner, inner),
    )


def controller_overrides(config: TaskConfig) -> dict[str, float]:
    """The controller's speeds along the curve, scaled with the robots' speed limit.

    Why: :func:`~formation_env.baselines.analytic.controller_params_for` scales the
    virtual particle's speed limit ``ref_v_max`` with ``v_max`` but not the phase-2 rate
    ``omega`` nor the ring law's ``ring_max_extra``, which are speeds in the library's
    units (v_max = 1). At the Robotarium's 0.2 m/s the star's common speed ``ω·L/2π``
    would be 91 % of ``ref_v_max``, leaving the ring law 0.013 m/s to spread the robots.
    Scaled by ``v_max / 1``, the ratios are the library's.

    Returns:
        ``ControllerParams`` overrides ``{"omega": ..., "ring_max_extra": ...}``.
    """
    from formation_env.control.params import ControllerParams

    base = ControllerParams()
    ratio = config.limits.v_max / base.v_max
    return {"omega": base.omega * ratio, "ring_max_extra": base.ring_max_extra * ratio}


def initial_poses(
    config: TaskConfig, seed: int, profile: RobotariumProfile = ROBOTARIUM
) -> np.ndarray:
    """Random start poses ``(3, N)`` (rps's layout) in the config's spawn region.

    Positions at least ``profile.start_separation`` apart (rejection sampling from a
    Generator seeded with ``seed``), headings uniform in (−π, π].

    Raises:
        ValueError: the region cannot hold the swarm at that separation.
    """
    rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
    lo = np.asarray(config.spawn.low, dtype=np.float64)
    hi = np.asarray(config.spawn.high, dtype=np.float64)
    n = config.n_robots
    pts: list[np.ndarray] = []
    for _ in range(200_000):
        if len(pts) == n:
            break
        p = rng.uniform(lo, hi)
        if all(float(np.hypot(*(p - q))) >= profile.start_separation for q in pts):
            pts.append(p)
    if len(pts) < n:
        raise ValueError(
            f"cannot place {n} robots {profile.start_separation} m apart in the spawn region"
        )
    heading = np.pi - rng.uniform(0.0, 2.0 * np.pi, size=n)
    xy = np.stack(pts)
    return np.vstack([xy[:, 0], xy[:, 1], heading])
