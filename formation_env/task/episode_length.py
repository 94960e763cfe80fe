"""The default episode length: a model of the reference policy's time to formation.

Why a model: a constant episode length per spacing is too short on some shapes and wastes
steps on others. Measured on three shapes outside the library at N = 8, the reference
policy formed a chain in 32–44 s, so 800 steps (40 s) left it a success rate of 0.00,
0.08 and 0.67, and 2400 steps 1.00 on all three. The time to form grows with the curve's
length, with the spawn region's distance to the curve and, on an evenly spaced ring, with
the swarm size; a default derived from those numbers gives every task (a library shape or
a user's) the time the reference policy needs, plus the success criterion's hold.

The model (``docs/episode_length.md`` tabulates the fit)::

    T = a + b · D / v₁ + c · P / v₂ + e · F(N)

* ``D / v₁``, the arrival: ``D`` is the largest distance from a spawn point to the curve
  (:func:`arrival_distance`) and ``v₁`` the speed at which a robot approaches the curve,
  ``v_max`` for a point robot and the virtual reference particle's ``0.7 · v_max`` for a
  unicycle (``ControllerParams.ref_v_max``);
* ``P / v₂``, the travel along the curve of phase 2: ``P`` is the perimeter and ``v₂`` the
  top speed of the ring law along the curve, ``ω·P/2π + 0.45`` (``ControllerParams.omega``,
  ``ring_max_extra``), which does not scale with ``v_max`` (the controller's constants are
  absolute), capped at the unicycle's reference speed ``0.7 · v_max`` (or ``v_max``);
* ``F(N)``, what the swarm size adds: on an ``"even"`` ring the slowest mode of the ring
  Laplacian, whose time constant is ``1 / (k·(1 − cos 2π/N))`` with the ring gain
  ``k = 4`` 1/s (:func:`formation_env.control.formation.ring_speed`), so it grows as N²;
  on a ``"fixed"`` chain the chain's length ``(N − 1)·d_des / v₂``, the distance the
  cascade of followers closes behind the waiting head (its fitted weight is 0 for
  unicycles: a longer chain leaves less of the curve to gather, and the measured chains
  of d_des = 0.2 formed faster than those of 0.1; point chains grow with N);
* without a spacing (the v0 task, reach the curve) only ``a`` and the arrival count.

``a``, ``c`` and ``e`` are fitted per spacing and robot model by quantile regression at
the 0.98 quantile of the measured times, with ``b = 1`` (:data:`CONSTANTS`), and
:func:`default_episode_length` turns ``T`` into steps: ``MARGIN · T`` plus the success
criterion's hold window (:func:`formation_env.task.success.success_criterion`), rounded
up to a multiple of :data:`ROUND_STEPS`.

The module takes plain numbers (:class:`EpisodeTask`), so that :mod:`formation_env.config`
can call it without an import cycle; :func:`episode_task` builds the inputs from a shape and
a task's fields.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.limits import DEFAULT_DT, DEFAULT_V_MAX
from formation_env.task.spacing import SPACINGS, check_spacing_fits
from formation_env.task.success import CHAIN_TOLERANCE, MIN_PAIR_DISTANCE, success_criterion

__all__ = [
    "CONSTANTS",
    "DYNAMICS",
    "MARGIN",
    "PHASE2_OMEGA",
    "REF_SPEED_RATIO",
    "RING_GAIN",
    "RING_MAX_EXTRA",
    "ROUND_STEPS",
    "ModelConstants",
    "EpisodeTask",
    "arrival_distance",
    "default_episode_length",
    "episode_task",
    "features",
    "spawn_points",
    "time_to_formation",
]

#: the robot models (as :data:`formation_env.config.DYNAMICS`, not imported: no cycle)
DYNAMICS: tuple[str, ...] = ("unicycle", "point")
#: the reference policy's controller constants the model reads (the defaults of
#: :class:`formation_env.control.ControllerParams`; a test checks that they agree):
#: the virtual reference particle's speed as a share of ``v_max`` (``ref_v_max / v_max``)
REF_SPEED_RATIO: float = 0.7
#: ω of the phase-2 clock, rad/s of normalised arc length (``omega``)
PHASE2_OMEGA: float = 0.15
#: the ring law's largest speed above the common ω·P/2π, units/s (``ring_max_extra``)
RING_MAX_EXTRA: float = 0.45
#: the ring law's gain k, 1/s (``ring_gain``)
RING_GAIN: float = 4.0
#: the episode length is this multiple of the model's time, plus the hold window: room for
#: the slowest episodes above the fitted quantile (1.14× in the fit's data, 1.19× on
#: shapes outside the library) and for shapes unlike any measured
MARGIN: float = 1.3
#: episode lengths are rounded up to a multiple of this many steps
ROUND_STEPS: int = 100


class ModelConstants(NamedTuple):
    """The fitted constants of one spacing and robot model: ``T = a + b·D/v₁ + c·P/v₂ + e·F``.

    Attributes:
        a: the fixed part, s (turning onto the curve, the tracking transients, settling
            within the tolerances).
        b: the weight of the arrival time ``D / v₁`` (1 would be a straight run at v₁).
        c: the weight of the along-curve travel time ``P / v₂``.
        e: the weight of the swarm-size term ``F(N)`` (s per s).
    """

    a: float
    b: float
    c: float
    e: float


#: fitted by ``python -m benchmarks.episode_length_fit --fit-only`` to
#: ``docs/data/episode_length_fit.json``: quantile regression at the 0.98 quantile of every
#: measured episode (coefficients ≥ 0, the arrival weight b pinned at 1: a straight run at
#: v₁). The data: the reference policy on the 9 library shapes × N ∈ {3, 5, 6, 8, 12, 24}
#: × both spacings, unicycles, 8 seeds each; circle, star and heart with point robots at
#: N ∈ {3, 8, 24}; the v0 task on four shapes; the star with other spawn boxes and
#: v_max = 0.5; chains with d_des = 0.2. A chain's length earns no weight for unicycles
#: (e = 0): a longer chain leaves less of the curve to gather, and formed faster. The v0
#: point robots were not measured; they take the v0 unicycle constants.
CONSTANTS: Mapping[tuple[str | None, str], ModelConstants] = MappingProxyType(
    {
        ("even", "unicycle"): ModelConstants(a=2.6473, b=1.0, c=1.1562, e=1.4521),
        ("even", "point"): ModelConstants(a=0.0, b=1.0, c=1.1385, e=0.8110),
        ("fixed", "unicycle"): ModelConstants(a=0.0, b=1.0, c=3.0760, e=0.0),
        ("fixed", "point"): ModelConstants(a=0.0, b=1.0, c=1.0452, e=0.7804),
        (None, "unicycle"): ModelConstants(a=8.7465, b=1.0, c=0.0, e=0.0),
        (None, "point"): ModelConstants(a=8.7465, b=1.0, c=0.0, e=0.0),
    }
)


class EpisodeTask(NamedTuple):
    """The numbers of a task that its time to formation depends on.

    Attributes:
        perimeter: the curve's length P.
        n_robots: the swarm size N.
        spacing: ``"even"``, ``"fixed"`` or ``None`` (the v0 task, reach the curve).
        arrival_distance: D, the largest distance from a spawn point to the curve
            (:func:`arrival_distance`; a robot starting there arrives last).
        d_des: the chain's link length (fixed spacing).
        v_max: the robots' speed limit (``config.limits.v_max``).
        dynamics: ``"unicycle"`` or ``"point"``.
        dt: the control period, s.
    """

    perimeter: float
    n_robots: int
    spacing: str | None
    arrival_distance: float
    d_des: float = 0.1
    v_max: float = DEFAULT_V_MAX
    dynamics: str = "unicycle"
    dt: float = DEFAULT_DT


def _positive(name: str, value: Any, *, zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not zero):
        bound = ">= 0" if zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return v


def _checked(task: EpisodeTask) -> EpisodeTask:
    """``task`` with its numbers validated, or a ValueError that names the wrong one.

    Why: a default episode length of an impossible task would hide the mistake behind a
    success rate of 0; the chain that cannot fit on the curve is refused with the same
    message as the task config's (:func:`~formation_env.task.spacing.check_spacing_fits`).
    """
    if not isinstance(task, EpisodeTask):
        raise ValueError(f"expected an EpisodeTask, got {type(task).__name__}")
    n = task.n_robots
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n_robots must be an integer >= 1, got {n!r}")
    if task.spacing is not None and task.spacing not in SPACINGS:
        raise ValueError(f"spacing must be one of {list(SPACINGS)} or None, got {task.spacing!r}")
    if task.dynamics not in DYNAMICS:
        raise ValueError(f"dynamics must be one of {list(DYNAMICS)}, got {task.dynamics!r}")
    out = EpisodeTask(
        perimeter=_positive("perimeter", task.perimeter),
        n_robots=int(n),
        spacing=task.spacing,
        arrival_distance=_positive("arrival_distance", task.arrival_distance, zero=True),
        d_des=_positive("d_des", task.d_des),
        v_max=_positive("v_max", task.v_max),
        dynamics=task.dynamics,
        dt=_positive("dt", task.dt),
    )
    if out.spacing is not None:
        check_spacing_fits(
            out.spacing,
            out.n_robots,
            out.d_des,
            out.perimeter,
            min_distance=MIN_PAIR_DISTANCE,
            link_tolerance=CHAIN_TOLERANCE[out.dynamics],
            shape=f"a curve of perimeter {out.perimeter:.4g}",
        )
    return out


def _speeds(task: EpisodeTask) -> tuple[float, float]:
    """``(v₁, v₂)``: the approach speed and the ring law's top speed along the curve."""
    v1 = task.v_max * (REF_SPEED_RATIO if task.dynamics == "unicycle" else 1.0)
    ring = PHASE2_OMEGA * task.perimeter / (2.0 * math.pi) + RING_MAX_EXTRA
    return v1, min(ring, v1)


def features(task: EpisodeTask) -> NDArray[np.float64]:
    """The model's regressors ``[1, D/v₁, P/v₂, F(N)]`` in seconds (see the module).

    Raises:
        ValueError: an impossible task (see :class:`EpisodeTask`), naming the number.
    """
    task = _checked(task)
    v1, v2 = _speeds(task)
    n = task.n_robots
    if task.spacing is None:
        travel, size = 0.0, 0.0
    elif task.spacing == "even":
        travel = task.perimeter / v2
        size = 0.0 if n < 2 else 1.0 / (RING_GAIN * (1.0 - math.cos(2.0 * math.pi / n)))
    else:
        travel = task.perimeter / v2
        size = (n - 1) * task.d_des / v2
    return np.array([1.0, task.arrival_distance / v1, travel, size])


def time_to_formation(task: EpisodeTask) -> float:
    """The model's time (s) the reference policy takes to form on ``task``.

    A high quantile, not the mean: :data:`CONSTANTS` are fitted to the 0.98 quantile of
    the measured times, so about one episode in fifty takes longer (at most 1.14 times
    as long in the fit's data, 1.19 on the held-out shapes); the margin of
    :func:`default_episode_length` covers those.

    Raises:
        ValueError: an impossible task, naming the number.
    """
    x = features(task)
    k = CONSTANTS[(task.spacing, task.dynamics)]
    return float(x @ np.array([k.a, k.b, k.c, k.e]))


class _CriterionInputs(NamedTuple):
    """The fields of a TaskConfig that :func:`success_criterion` reads."""

    spacing: str | None
    dt: float
    dynamics: str


def _hold_steps(spacing: str | None, dt: float, dynamics: str) -> int:
    """The success criterion's window in samples (its own rule, not a copy of it)."""
    criterion = success_criterion(_CriterionInputs(spacing, dt, dynamics))  # type: ignore[arg-type]
    return int(criterion.window)


def default_episode_length(task: EpisodeTask) -> int:
    """The default ``max_cycles`` of a task: room for the formation and its hold.

    ``ceil(MARGIN · T / dt)`` steps for the model's time to formation ``T``
    (:func:`time_to_formation`), plus the success criterion's window (the formation must
    hold for the last 5 s of a formation task, the last sample of a v0 task), rounded up
    to a multiple of :data:`ROUND_STEPS`.

    Raises:
        ValueError: an impossible task, naming the number.
    """
    task = _checked(task)
    t = time_to_formation(task)
    steps = math.ceil(MARGIN * t / task.dt - 1e-9) + _hold_steps(
        task.spacing, task.dt, task.dynamics
    )
    return max(ROUND_STEPS, ROUND_STEPS * math.ceil(steps / ROUND_STEPS))


def spawn_points(low: ArrayLike, high: ArrayLike, grid: int = 33) -> NDArray[np.float64]:
    """A ``grid × grid`` lattice over the spawn box, corners included, ``(grid², 2)``.

    Why a lattice and not the corners: a curve that reaches outside the box can be
    farthest from a point inside it (the centre of a large circle).
    """
    lo = np.asarray(low, dtype=np.float64)
    hi = np.asarray(high, dtype=np.float64)
    xs = np.linspace(lo[0], hi[0], grid)
    ys = np.linspace(lo[1], hi[1], grid)
    return np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)


def arrival_distance(shape: Any, points: ArrayLike) -> float:
    """The largest distance from ``points`` ``(M, 2)`` to the curve of ``shape``.

    Args:
        shape: a :class:`~formation_env.shapes.Shape` (its ``closest``).
        points: the spawn positions, or a lattice over the spawn box (:func:`spawn_points`).
    """
    _, dist = shape.closest(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    return float(np.max(dist))


def episode_task(
    shape: Any,
    *,
    n_robots: int,
    spacing: str | None,
    spawn_low: ArrayLike = (-2.5, -2.5),
    spawn_high: ArrayLike = (2.5, 2.5),
    spawn_positions: ArrayLike | None = None,
    d_des: float = 0.1,
    v_max: float = DEFAULT_V_MAX,
    dynamics: str = "unicycle",
    dt: float = DEFAULT_DT,
) -> EpisodeTask:
    """The model's inputs for ``shape`` and a task's fields (a config's, or a user's).

    The arrival distance is taken over the fixed spawn positions when given, else over a
    lattice of the spawn box (:func:`spawn_points`); the defaults are
    :class:`formation_env.config.SpawnRegion`'s.
    """
    pts = spawn_points(spawn_low, spawn_high) if spawn_positions is None else spawn_positions
    return EpisodeTask(
        perimeter=float(shape.perimeter),
        n_robots=n_robots,
        spacing=spacing,
        arrival_distance=arrival_distance(shape, pts),
        d_des=d_des,
        v_max=v_max,
        dynamics=dynamics,
        dt=dt,
    )
