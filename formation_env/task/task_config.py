"""The task configuration of every environment: frozen dataclasses with the paper's defaults.

One :class:`TaskConfig` describes a formation task completely (shape, swarm, dynamics,
timing, sensing, limits, spawn region, reward weights). The PettingZoo env, the Gymnasium
env, the native vector env and the analytic reference policy all read the same object
(``env.config``), so a policy never needs hidden simulator state to know the task.

The defaults reproduce the paper's settings where the paper gives them (d_des = 0.1,
section 5; the 7-harmonic star with six robots, section 5.1) and document our choice where
it leaves them open (control period, actuator limits, sensing radius, arena).

:meth:`TaskConfig.from_kwargs` turns the flat keyword arguments of the environments into a
validated config and rejects unknown keys with the list of valid ones.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from formation_env.limits import DEFAULT_DT, DEFAULT_V_MAX, DEFAULT_W_MAX
from formation_env.safety.barrier_params import DEFAULT_SAFETY_GAIN, check_safety_settings
from formation_env.task.schedule import FormationSchedule, step_times
from formation_env.task.spacing import SPACINGS, check_spacing_fits
from formation_env.task.success import CHAIN_TOLERANCE, MIN_PAIR_DISTANCE

if TYPE_CHECKING:
    from formation_env.shapes import Shape

__all__ = [
    "DYNAMICS",
    "MAX_LENGTH",
    "MAX_REWARD_WEIGHT",
    "MIN_SENSING_FACTOR",
    "RobotLimits",
    "SpawnRegion",
    "RewardWeights",
    "TaskConfig",
    "ENV_KWARGS",
    "UnknownArgumentError",
    "V0_MAX_CYCLES",
    "FORMATION_MAX_CYCLES",
    "FORMATION_REWARD_WEIGHTS",
    "V1_REWARD_WEIGHTS",
    "LEARNING_REWARD_WEIGHTS",
    "default_reward_weights",
    "default_max_cycles",
    "task_max_cycles",
]

#: the two robot models of the paper: eq. (6) unicycle and eq. (16) point particle
DYNAMICS: tuple[str, ...] = ("unicycle", "point")
#: the sensing radius must be at least this multiple of d_des (the controller's cut-off)
MIN_SENSING_FACTOR: float = 1.5
#: largest observation bound accepted (float32 overflows at 3.4e38; keep far below)
MAX_LENGTH: float = 1e30
#: largest reward weight accepted (a larger one can overflow the float64 reward)
MAX_REWARD_WEIGHT: float = 1e30
#: the default target (a config with a schedule must leave ``shape`` at it)
_DEFAULT_SHAPE = "star"


def _check_distinct(points: np.ndarray) -> None:
    """Refuse two robots given the same start position (their bearing is undefined)."""
    uniq, inverse, counts = np.unique(points, axis=0, return_inverse=True, return_counts=True)
    if len(uniq) < len(points):
        dup = int(np.nonzero(counts > 1)[0][0])
        which = np.nonzero(inverse.reshape(-1) == dup)[0].tolist()
        raise ValueError(
            f"spawn positions of robots {which} are identical: {tuple(uniq[dup].tolist())}"
        )


def _check_spread(points: np.ndarray) -> None:
    """Refuse start positions closer than the success criterion's minimum pair distance.

    Why: the closest approach counts from the reset, so two robots started closer than
    :data:`~formation_env.task.success.MIN_PAIR_DISTANCE` make every episode a failure,
    whatever the policy does. (Robots may start in contact above that distance: the
    collision and proximity terms are tested that way.)
    """
    if len(points) < 2:
        return
    from scipy.spatial import cKDTree  # scipy only where fixed starts are given

    dist, idx = cKDTree(points).query(points, k=2)
    i = int(np.argmin(dist[:, 1]))
    d = float(dist[i, 1])
    if d < MIN_PAIR_DISTANCE:
        a, b = sorted((i, int(idx[i, 1])))
        raise ValueError(
            f"spawn positions of robots {a} and {b} are {d:.4g} apart, closer than the "
            f"{MIN_PAIR_DISTANCE:g} two robots must keep for an episode to succeed (the "
            f"closest approach counts from the start): {tuple(points[a].tolist())}, "
            f"{tuple(points[b].tolist())}"
        )


def _finite(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    """Return ``value`` as a float or raise a ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def _pair(name: str, value: Any) -> tuple[float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a pair of numbers, got {value!r}") from exc
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite pair (x, y), got {value!r}")
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class RobotLimits:
    """Physical limits of one robot.

    Attributes:
        v_max: linear speed limit (units/s). Unicycles: ``|u1| ≤ v_max``; points:
            ``‖v‖ ≤ v_max``. Default :data:`formation_env.limits.DEFAULT_V_MAX`.
        w_max: angular rate limit of a unicycle (rad/s), ``|u2| ≤ w_max``.
        radius: body radius, used for collisions and drawing. The paper asks that
            d_des be no less than the distance between two robot centres in contact,
            so ``2·radius ≤ d_des`` (checked by :class:`TaskConfig`).
    """

    v_max: float = DEFAULT_V_MAX
    w_max: float = DEFAULT_W_MAX
    radius: float = 0.025

    def __post_init__(self) -> None:
        object.__setattr__(self, "v_max", _finite("v_max", self.v_max, positive=True))
        object.__setattr__(self, "w_max", _finite("w_max", self.w_max, positive=True))
        object.__setattr__(self, "radius", _finite("robot_radius", self.radius, nonneg=True))


@dataclass(frozen=True)
class SpawnRegion:
    """The paper's "predefined area" where robots start (section 4).

    Robots start uniformly at random in the axis-aligned box ``[low, high]`` (world
    frame), at least ``min_separation`` apart, with a uniform random heading, unless
    ``positions`` / ``heading`` fix them (the single-robot scenario starts at (2.5, −2)).

    Attributes:
        low: lower-left corner ``(x, y)`` of the box.
        high: upper-right corner ``(x, y)``.
        positions: fixed start positions, one ``(x, y)`` per robot, or ``None``; no two
            closer than the success criterion's minimum pair distance (0.03).
        heading: fixed start heading in radians for every robot, or ``None`` (uniform).
        min_separation: minimal start distance between robots; ``None`` means twice the
            robot radius (no overlapping bodies at the start).
    """

    low: tuple[float, float] = (-2.5, -2.5)
    high: tuple[float, float] = (2.5, 2.5)
    positions: tuple[tuple[float, float], ...] | None = None
    heading: float | None = None
    min_separation: float | None = None

    def __post_init__(self) -> None:
        low = _pair("spawn low", self.low)
        high = _pair("spawn high", self.high)
        if not (low[0] < high[0] and low[1] < high[1]):
            raise ValueError(f"spawn region needs low < high componentwise, got {low}, {high}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        if self.positions is not None:
            try:
                pts = np.asarray(self.positions, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"spawn positions must be (x, y) pairs, got {self.positions!r}"
                ) from exc
            if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0 or not np.all(np.isfinite(pts)):
                raise ValueError(
                    f"spawn positions must be a non-empty sequence of finite (x, y) pairs, "
                    f"got {self.positions!r}"
                )
            _check_distinct(pts)
            _check_spread(pts)
            object.__setattr__(self, "positions", tuple((float(x), float(y)) for x, y in pts))
        if self.heading is not None:
            object.__setattr__(self, "heading", _finite("spawn heading", self.heading))
        if self.min_separation is not None:
            object.__setattr__(
                self, "min_separation", _finite("min_separation", self.min_separation, nonneg=True)
            )

    @property
    def area(self) -> float:
        """Area of the spawn box."""
        return (self.high[0] - self.low[0]) * (self.high[1] - self.low[1])


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-robot reward terms (:mod:`formation_env.rewards`).

    ``reward = Σ weight · term``; a weight of 0 switches a term off (it is still reported
    in ``infos[agent]["reward_terms"]``). All terms are ≤ 0.

    Attributes:
        distance: algebraic distance, ``−s·log(1 + |F|/s)`` with s the shape size (on).
        spring: spring error over the two nearest neighbours (on).
        collision: number of the two nearest neighbours in contact (off).
        effort: mean squared normalised action (off).
        tracking: distance to the phase-2 EFD tracking target (off).
        geometric: minus the geometric distance to the curve (off; on in v2).
        precision: the bonus ``exp(−δ/0.01)`` for the last millimetres to the curve (off;
            on in v2).
        proximity: the linear penalty of the two nearest neighbours closer than 0.06
            (off; on in v2).
        spacing: arc-length error of the robot's link to the robot ahead along the curve
            (:mod:`formation_env.task.spacing`); the same error as the success criterion's.
            Off on the v0 tasks (which have no spacing), on for the v1 and v2 tasks.
        spacing_precision: the bonus ``exp(−e/(τ/2))`` of that link error e, τ its
            success tolerance (off; on in v2).

    The field order is the terms' reporting order (``rewards.TERM_NAMES`` then
    ``rewards.SPACING_TERMS``).
    """

    distance: float = 1.0
    spring: float = 1.0
    collision: float = 0.0
    effort: float = 0.0
    tracking: float = 0.0
    geometric: float = 0.0
    precision: float = 0.0
    proximity: float = 0.0
    spacing: float = 0.0
    spacing_precision: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            w = _finite(f"reward weight {f.name!r}", getattr(self, f.name), nonneg=True)
            if w > MAX_REWARD_WEIGHT:
                raise ValueError(
                    f"reward weight {f.name!r} = {w:g} exceeds {MAX_REWARD_WEIGHT:g}: the "
                    "weighted terms could overflow to an infinite reward"
                )
            object.__setattr__(self, f.name, w)

    def as_dict(self) -> dict[str, float]:
        """The weights keyed by term name (the keys of ``reward_terms``)."""
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


#: episode length of a reach-the-curve task (``spacing=None``): 40 s at the default period
V0_MAX_CYCLES = 800
#: episode length of a formation task (``spacing`` set): 60 s, room for the chain
FORMATION_MAX_CYCLES = 1200
#: reward weights of the v1 formation tasks: the curve distance and the spacing link error
#: (the success criterion's own error); the spring term, which fights even spacing, is off
V1_REWARD_WEIGHTS: Mapping[str, float] = MappingProxyType(
    RewardWeights(distance=1.0, spring=0.0, spacing=1.0).as_dict()
)
#: reward weights of the v2 formation tasks, the reward PPO learns the formation from (the
#: terms are in :mod:`formation_env.rewards`): the geometric distance instead of the
#: algebraic one (flat inside a star), the two precision bonuses for the last part of each
#: tolerance, the link error, and the contact and proximity penalties (success fails on
#: any approach closer than 0.03)
LEARNING_REWARD_WEIGHTS: Mapping[str, float] = MappingProxyType(
    RewardWeights(
        distance=0.0,
        spring=0.0,
        geometric=1.0,
        precision=1.0,
        spacing=1.0,
        spacing_precision=1.0,
        collision=3.0,
        proximity=3.0,
    ).as_dict()
)
#: reward weights of a formation task built by keywords: the newest version's (v2)
FORMATION_REWARD_WEIGHTS: Mapping[str, float] = LEARNING_REWARD_WEIGHTS


def default_reward_weights(spacing: str | None) -> RewardWeights:
    """The weights a task gets when none are given: the v0 ones, or a formation task's
    (those of the newest formation version, v2).

    Why a function of the spacing: a task built by keywords (``spacing="fixed"``) must be
    the task of its id (``Star6Chain-v2``), reward included, whichever way it is built.
    The older versions pin their own weights (``formation_v1``, the v1 ids).
    """
    return RewardWeights() if spacing is None else RewardWeights(**FORMATION_REWARD_WEIGHTS)


def default_max_cycles(spacing: str | None) -> int:
    """The constant episode length of a task the length model does not cover: the v0
    tasks (``spacing=None``; 800 steps, as they were published) and the formation tasks
    whose target is not one fixed curve (a ``shape_sampler`` or a ``schedule``: 1200)."""
    return V0_MAX_CYCLES if spacing is None else FORMATION_MAX_CYCLES


def task_max_cycles(config: TaskConfig) -> int:
    """The episode length a task gets when none is given.

    A formation task on one fixed curve gets the length model's
    (:func:`formation_env.task.episode_length.default_episode_length`: the reference
    policy's time to formation on that curve, swarm and spawn region, with a margin, plus
    the success criterion's hold), so that the reference succeeds on any library or user
    shape; the others :func:`default_max_cycles`.
    """
    if config.spacing is None or config.schedule is not None or config.shape_sampler is not None:
        return default_max_cycles(config.spacing)
    from formation_env.task.episode_length import default_episode_length, episode_task

    spawn = config.spawn
    task = episode_task(
        _resolve_shape(config.shape),
        n_robots=config.n_robots,
        spacing=config.spacing,
        spawn_low=spawn.low,
        spawn_high=spawn.high,
        spawn_positions=spawn.positions,
        d_des=config.d_des,
        v_max=config.limits.v_max,
        dynamics=config.dynamics,
        dt=config.dt,
    )
    return default_episode_length(task)


def _weights(value: Any, base: RewardWeights) -> RewardWeights:
    """``value`` as weights: an instance as it is, a mapping over ``base`` (only the terms it
    names change; an unknown name is refused), ``None`` as ``base``."""
    if value is None:
        return base
    if isinstance(value, Mapping):
        valid = list(base.as_dict())
        unknown = sorted(set(value) - set(valid))
        if unknown:
            raise ValueError(f"unknown rewards field(s) {unknown}; valid fields: {valid}")
        return dataclasses.replace(base, **value)
    return _coerce(RewardWeights, "rewards", value)


class UnknownArgumentError(TypeError, ValueError):
    """An unknown keyword argument of an environment.

    A ``TypeError`` because that is Python's convention for an unexpected keyword (libraries
    such as TorchRL probe optional arguments and catch it), and a ``ValueError`` because the
    environments refuse every invalid input with one, so callers catching either keep working.
    """


def _coerce(cls: type, name: str, value: Any) -> Any:
    """Accept an instance of ``cls`` or a mapping of its fields."""
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(value) - set(valid))
        if unknown:
            raise ValueError(f"unknown {name} field(s) {unknown}; valid fields: {valid}")
        return cls(**value)
    raise ValueError(f"{name} must be a {cls.__name__} or a mapping, got {type(value).__name__}")


@dataclass(frozen=True)
class TaskConfig:
    """A complete formation task.

    Attributes:
        shape: a library shape name (see ``formation_env.shapes.list_shapes()``), a file
            path accepted by ``load_shape``, or a ``Shape`` object. Default: the paper's
            7-harmonic star (IP degree 14).
        shape_sampler: optional callable ``sampler(rng: np.random.Generator) -> Shape``;
            when set, a new shape is drawn at every reset and ``shape`` is ignored.
        n_robots: swarm size N (≥ 1). Default 6 (section 5.1).
        dynamics: ``"unicycle"`` (eq. (6), default) or ``"point"`` (eq. (16)).
        spacing: ``"even"`` (the N robots share the whole curve, arc gaps of P/N),
            ``"fixed"`` (one chain with arc gaps of ``d_des``, the paper's spacing) or
            ``None`` (the v0 task: reach the curve; spacing is reported, not required).
            Sets the ring observations, the spacing reward term and the success
            criterion (:mod:`formation_env.task`).
        max_cycles: episode length in steps; episodes truncate there. Default (``None``):
            800 (40 s) for a reach-the-curve task; for a formation task on one curve the
            length model's (:func:`task_max_cycles`, ``docs/episode_length.md``), 1200
            (60 s) with a shape sampler or a schedule (:func:`default_max_cycles`).
        dt: control period in seconds (zero-order hold).
        d_des: desired spring length between neighbours (paper: 0.1).
        sensing_radius: neighbours farther than this are not sensed (the spring cut-off of
            section 4.1; the paper gives no value). Default 0.5 = 5·d_des; at least
            1.5·d_des, the controller's spring cut-off.
        arena_half_size: robots are confined to ``[−A, A]²`` around the world origin (a
            wall: positions are clamped), which keeps every observation bounded.
        curve_tolerance: a robot closer than this to the curve is "on the curve"; it then
            latches its phase-2 tracking target.
        spring_tolerance: max ``|d − d_des|`` over its existing neighbours for a robot on
            the curve to count as "in formation".
        tracking_rate: ω of eq. (26), the rate (rad/s of the EFD parameter) at which a
            latched phase-2 tracking target advances counter-clockwise.
        limits: :class:`RobotLimits`.
        spawn: :class:`SpawnRegion`.
        rewards: :class:`RewardWeights`, or a mapping of some of its terms, which replace
            only those terms of the task's default weights (:func:`default_reward_weights`:
            distance and spring for a reach-the-curve task, distance and spacing for a
            formation task); ``None`` gives the default.
        schedule: a :class:`~formation_env.task.schedule.FormationSchedule` (switching
            shapes, a moving, turning and scaling frame) or ``None`` for a static target;
            it replaces ``shape`` (a ``shape`` other than the default or the schedule's
            first shape is refused: it would be ignored) and needs a ``spacing`` (a
            formation task).
        safety_filter: ``"barrier"`` passes every action through the decentralised
            barrier-certificate filter of :mod:`formation_env.safety` before the dynamics
            (no pair comes closer than ``safety_distance``; robots stay in the arena), or
            ``None`` (default) for none. Infos then report ``safety_active`` and
            ``safety_correction`` per robot.
        safety_distance: the filter's smallest centre distance; ``None`` = two robot radii
            (bodies touching). Below ``d_des``.
        safety_gain: the filter's barrier rate γ ∈ (0, 1]: the share of a pair's slack one
            step may consume (default 0.5).

    A formation task (``spacing`` set) is refused where it can never succeed: more robots
    evenly spread than the perimeter leaves room for, or a chain longer than the curve
    (:func:`~formation_env.task.spacing.check_spacing_fits`); its shapes are loaded for
    that check (cached, so the environment reuses them).
    """

    shape: Any = _DEFAULT_SHAPE
    shape_sampler: Callable[[np.random.Generator], Shape] | None = None
    n_robots: int = 6
    dynamics: str = "unicycle"
    spacing: str | None = None
    max_cycles: int | None = None
    dt: float = DEFAULT_DT
    d_des: float = 0.1
    sensing_radius: float = 0.5
    arena_half_size: float = 4.0
    curve_tolerance: float = 0.05
    spring_tolerance: float = 0.05
    tracking_rate: float = 0.2
    limits: RobotLimits = field(default_factory=RobotLimits)
    spawn: SpawnRegion = field(default_factory=SpawnRegion)
    rewards: RewardWeights | Mapping[str, float] | None = None
    schedule: FormationSchedule | None = None
    safety_filter: str | None = None
    safety_distance: float | None = None
    safety_gain: float = DEFAULT_SAFETY_GAIN

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if isinstance(self.shape, (str, bytes)) or hasattr(self.shape, "__fspath__"):
            if isinstance(self.shape, str) and not self.shape.strip():
                raise ValueError("shape must be a non-empty library name or path")
        elif not _is_shape(self.shape):
            raise ValueError(
                f"shape must be a library name, a path or a formation_env.shapes.Shape, "
                f"got {type(self.shape).__name__}"
            )
        if self.shape_sampler is not None and not callable(self.shape_sampler):
            raise ValueError("shape_sampler must be a callable rng -> Shape")
        if self.schedule is not None:
            if not isinstance(self.schedule, FormationSchedule):
                raise ValueError(
                    f"schedule must be a FormationSchedule, got {type(self.schedule).__name__}"
                )
            if self.shape_sampler is not None:
                raise ValueError("pass a schedule or a shape_sampler, not both")
            if self.spacing is None:
                raise ValueError("a schedule needs a spacing ('even' or 'fixed'): a formation task")
            if not (
                _same_spec(self.shape, _DEFAULT_SHAPE)
                or _same_spec(self.shape, self.schedule.shapes[0])
            ):
                raise ValueError(
                    f"pass a shape or a schedule, not both: the schedule's shapes "
                    f"{list(_label(x) for x in self.schedule.shapes)} are the targets, so "
                    f"shape={_label(self.shape)!r} would be ignored"
                )
        n = self.n_robots
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n_robots must be an integer >= 1, got {n!r}")
        set_(self, "n_robots", int(n))
        if not isinstance(self.dynamics, str) or self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics must be one of {list(DYNAMICS)}, got {self.dynamics!r}")
        if self.spacing is not None and self.spacing not in SPACINGS:
            raise ValueError(
                f"spacing must be one of {list(SPACINGS)} or None, got {self.spacing!r}"
            )
        mc = self.max_cycles
        if mc is not None and (
            isinstance(mc, bool) or not isinstance(mc, (int, np.integer)) or mc < 1
        ):
            raise ValueError(f"max_cycles must be an integer >= 1, got {mc!r}")
        set_(self, "dt", _finite("dt", self.dt, positive=True))
        set_(self, "d_des", _finite("d_des", self.d_des, positive=True))
        set_(self, "sensing_radius", _finite("sensing_radius", self.sensing_radius, positive=True))
        set_(
            self, "arena_half_size", _finite("arena_half_size", self.arena_half_size, positive=True)
        )
        set_(
            self, "curve_tolerance", _finite("curve_tolerance", self.curve_tolerance, positive=True)
        )
        set_(
            self,
            "spring_tolerance",
            _finite("spring_tolerance", self.spring_tolerance, positive=True),
        )
        set_(self, "tracking_rate", _finite("tracking_rate", self.tracking_rate))
        set_(self, "limits", _coerce(RobotLimits, "limits", self.limits))
        set_(self, "spawn", _coerce(SpawnRegion, "spawn", self.spawn))
        set_(self, "rewards", _weights(self.rewards, default_reward_weights(self.spacing)))
        if self.sensing_radius < MIN_SENSING_FACTOR * self.d_des * (1.0 - 1e-12):
            raise ValueError(
                f"sensing_radius ({self.sensing_radius:g}) must be at least "
                f"{MIN_SENSING_FACTOR}·d_des = {MIN_SENSING_FACTOR * self.d_des:g}: the "
                "controller's spring cut-off is 1.5·d_des, and a robot must sense a neighbour "
                "that its spring pulls"
            )
        biggest = max(3.0 * self.arena_half_size, self.sensing_radius)
        if biggest > MAX_LENGTH:
            raise ValueError(
                f"arena_half_size ({self.arena_half_size:g}) and sensing_radius "
                f"({self.sensing_radius:g}) must keep the observation bounds (3·arena, "
                f"sensing_radius) below {MAX_LENGTH:g}, or the float32 bounds become infinite"
            )
        if 2.0 * self.limits.radius > self.d_des:
            raise ValueError(
                f"2·robot_radius ({2 * self.limits.radius}) must not exceed d_des ({self.d_des}): "
                "robots at the desired spacing would overlap (paper, section 5)"
            )
        if self.safety_filter is None and self.safety_distance is not None:
            raise ValueError(
                f"safety_distance ({self.safety_distance!r}) needs safety_filter='barrier'"
            )
        check_safety_settings(self)
        a = self.arena_half_size
        sp = self.spawn
        if min(sp.low) < -a or max(sp.high) > a:
            raise ValueError(
                f"spawn region {sp.low}..{sp.high} must lie inside the arena [-{a}, {a}]^2"
            )
        if sp.positions is not None:
            if len(sp.positions) != self.n_robots:
                raise ValueError(
                    f"spawn positions give {len(sp.positions)} robots "
                    f"but n_robots = {self.n_robots}"
                )
            if np.max(np.abs(np.asarray(sp.positions))) > a:
                raise ValueError(f"spawn positions must lie inside the arena [-{a}, {a}]^2")
        modelled = self.spacing is not None and self.schedule is None and self.shape_sampler is None
        if self.max_cycles is None and not modelled:
            set_(self, "max_cycles", default_max_cycles(self.spacing))
        self._check_formation_fits()
        # a formation on one curve: the length model's, once the task is known to fit
        set_(
            self,
            "max_cycles",
            int(task_max_cycles(self) if self.max_cycles is None else self.max_cycles),
        )

    def _check_formation_fits(self) -> None:
        """Refuse a formation task that can never succeed on its target's perimeter.

        :func:`~formation_env.task.spacing.check_spacing_fits` on every target: the
        shape, or each shape of a schedule at the smallest scale its frame takes during
        the episode (sampled at every step; a conservative test, which does not depend on
        when a shape is the target). A ``shape_sampler`` draws its shapes at reset, so
        they are not checked here.

        Why here: a v1 episode of an impossible task runs and reports a success rate of
        0, a quiet wrong answer. Only formation tasks (``spacing`` set) resolve their
        shapes here (library shapes and files are cached, so the environment reuses the
        object); a v0 config stays light (it loads neither numba nor a shape).
        """
        if self.spacing is None or self.n_robots < 2 or self.shape_sampler is not None:
            return
        if self.schedule is None:
            targets: list[tuple[Any, float]] = [(self.shape, 1.0)]
        else:
            smallest = min(
                float(np.min(self.schedule.pose_at(times).scale))
                for times in step_times(self.max_cycles, self.dt)
            )  # in chunks: the memory does not grow with the episode's length
            targets = [(spec, smallest) for spec in self.schedule.shapes]
        min_distance = max(MIN_PAIR_DISTANCE, 2.0 * self.limits.radius)
        for spec, scale in targets:
            shape = _resolve_shape(spec)
            name = f"shape {getattr(shape, 'name', _label(spec))!r}"
            if scale < 1.0:
                name += f", which the schedule shrinks to scale {scale:.4g},"
            elif scale > 1.0:
                name += f" at its smallest scale {scale:.4g}"
            check_spacing_fits(
                self.spacing,
                self.n_robots,
                self.d_des,
                scale * float(shape.perimeter),
                min_distance=min_distance,
                link_tolerance=CHAIN_TOLERANCE[self.dynamics],
                shape=name,
            )

    # ------------------------------------------------------------------ derived values
    @property
    def min_separation(self) -> float:
        """Minimal start distance between robots (default: two radii, no overlap)."""
        ms = self.spawn.min_separation
        return 2.0 * self.limits.radius if ms is None else ms

    @property
    def spring_saturation(self) -> float:
        """``sensing_radius − d_des``: the spring error of an unsensed neighbour.

        Saturating the error there makes the spring reward continuous at the cut-off (a
        neighbour crossing the sensing radius does not make the reward jump) and bounded.
        """
        return self.sensing_radius - self.d_des

    @property
    def action_scale(self) -> np.ndarray:
        """Multiplier from a normalised action in [−1, 1]² to physical controls, (2,)."""
        if self.dynamics == "unicycle":
            return np.array([self.limits.v_max, self.limits.w_max])
        return np.array([self.limits.v_max, self.limits.v_max])

    @property
    def episode_seconds(self) -> float:
        """Simulated time of a full episode (a schedule must fit in it)."""
        return self.max_cycles * self.dt

    @property
    def agent_ids(self) -> tuple[str, ...]:
        """``robot_0 … robot_{N−1}``."""
        return tuple(f"robot_{i}" for i in range(self.n_robots))

    def replace(self, **changes: Any) -> TaskConfig:
        """A copy with ``changes`` applied and validated (the config itself is frozen)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> TaskConfig:
        """Build a config from the flat keyword arguments of the environments.

        Accepted keys are listed in :data:`ENV_KWARGS` (``render_mode`` is an environment
        argument, not part of the task). Grouped values may be passed as dataclasses or
        mappings (``limits``, ``spawn``, ``rewards`` / ``reward_weights``); flat ones
        (``v_max``, ``w_max``, ``robot_radius``, ``spawn_low`` …) override fields of the
        group. ``config=TaskConfig(...)`` starts from an existing config, ``task="Star6-v2"``
        from a registered task's (:mod:`formation_env.task.registry`; the Gymnasium and
        PettingZoo ids are registered that way).

        Raises:
            UnknownArgumentError: on an unknown key, listing the valid ones (a ``TypeError``
                and a ``ValueError``).
            ValueError: on an invalid value.
        """
        unknown = sorted(set(kwargs) - set(ENV_KWARGS))
        if unknown:
            # the parenthesis is Python's own wording, which callers that probe arguments match
            raise UnknownArgumentError(
                f"unknown keyword argument(s) {unknown} (got an unexpected keyword argument "
                f"{unknown[0]!r}); valid arguments: {sorted(ENV_KWARGS)}"
            )
        task = kwargs.pop("task", None)
        if task is not None:
            # a registered task by name or id: its config, then the keywords over it (a
            # partial reward_weights changes only the terms it names, as over config=)
            if "config" in kwargs:
                raise ValueError("pass only one of 'task' and 'config'")
            from formation_env.task.registry import get_task

            spec_kwargs = get_task(task).env_kwargs
            kwargs["config"] = cls.from_kwargs(**spec_kwargs)
            if "max_cycles" not in spec_kwargs:
                # the task's length is its default: derived again for the changed task
                kwargs.setdefault("max_cycles", None)
        base = kwargs.pop("config", None)
        given_base = base is not None
        if base is None:
            base = cls()
        elif not isinstance(base, TaskConfig):
            raise ValueError(f"config must be a TaskConfig, got {type(base).__name__}")
        schedule = kwargs.get("schedule", base.schedule)
        if (
            "shape" in kwargs
            and isinstance(schedule, FormationSchedule)
            and not _same_spec(kwargs["shape"], schedule.shapes[0])
        ):
            # the default's name passed on purpose is refused too (only here is it known
            # to be on purpose); naming the schedule's first shape drops nothing
            raise ValueError(
                "pass a shape or a schedule, not both: a schedule's shapes are the targets, "
                f"so shape={_label(kwargs['shape'])!r} would be ignored (a preset id such as "
                "Star6-v1 fixes its shape; make formation_env/Formation-v1 with the schedule)"
            )
        if "rewards" in kwargs and "reward_weights" in kwargs:
            raise ValueError("pass only one of 'rewards' and 'reward_weights'")
        if "reward_weights" in kwargs:
            kwargs["rewards"] = kwargs.pop("reward_weights")
        if "control_period" in kwargs:
            if "dt" in kwargs:
                raise ValueError("pass only one of 'dt' and 'control_period'")
            kwargs["dt"] = kwargs.pop("control_period")

        limits = _coerce(RobotLimits, "limits", kwargs.pop("limits", base.limits))
        lim_changes = {
            k_field: kwargs.pop(k_kw)
            for k_kw, k_field in (
                ("v_max", "v_max"),
                ("w_max", "w_max"),
                ("robot_radius", "radius"),
            )
            if k_kw in kwargs
        }
        if lim_changes:
            limits = dataclasses.replace(limits, **lim_changes)

        spawn = kwargs.pop("spawn", base.spawn)
        if isinstance(spawn, (tuple, list)) and len(spawn) == 2 and not isinstance(spawn[0], str):
            spawn = SpawnRegion(low=tuple(spawn[0]), high=tuple(spawn[1]))  # (low, high)
        spawn = _coerce(SpawnRegion, "spawn", spawn)
        sp_changes = {
            k_field: kwargs.pop(k_kw)
            for k_kw, k_field in (
                ("spawn_low", "low"),
                ("spawn_high", "high"),
                ("spawn_positions", "positions"),
                ("spawn_heading", "heading"),
            )
            if k_kw in kwargs
        }
        if sp_changes:
            spawn = dataclasses.replace(spawn, **sp_changes)

        # without config=, what the keywords leave unset is the default of the final task
        # (its spacing's weights and episode length), not that of the v0 default config
        rewards = kwargs.pop("rewards", None)
        if given_base:
            rewards = _weights(rewards, base.rewards)
        else:
            kwargs.setdefault("max_cycles", None)
        return dataclasses.replace(base, limits=limits, spawn=spawn, rewards=rewards, **kwargs)


def _is_shape(obj: Any) -> bool:
    """Duck-type test for a ``Shape`` (avoids importing the shapes package eagerly)."""
    return all(hasattr(obj, a) for a in ("ip_and_gradient", "closest", "efd", "center"))


def _same_spec(a: Any, b: Any) -> bool:
    """Whether two shape specs name the same target: one object, or equal names/paths."""
    if a is b:
        return True
    pathlike = (str, os.PathLike)
    return isinstance(a, pathlike) and isinstance(b, pathlike) and os.fspath(a) == os.fspath(b)


def _label(spec: Any) -> str:
    """A shape spec for a message: a Shape by its name, anything else as text."""
    return str(getattr(spec, "name", spec)) if _is_shape(spec) else str(spec)


def _resolve_shape(spec: Any) -> Any:
    """The shape object of a spec (library name, path or Shape), as the core builds it.

    ``load_shape`` caches library shapes and files, so the environment built from this
    config gets the same object without fitting it again.
    """
    if _is_shape(spec):
        return spec
    from formation_env.shapes import load_shape

    return load_shape(spec)


#: every keyword argument the environments accept (besides ``render_mode``)
ENV_KWARGS: tuple[str, ...] = (
    "config",
    "task",
    "shape",
    "shape_sampler",
    "n_robots",
    "dynamics",
    "spacing",
    "max_cycles",
    "dt",
    "control_period",
    "d_des",
    "sensing_radius",
    "arena_half_size",
    "curve_tolerance",
    "spring_tolerance",
    "tracking_rate",
    "limits",
    "v_max",
    "w_max",
    "robot_radius",
    "spawn",
    "spawn_low",
    "spawn_high",
    "spawn_positions",
    "spawn_heading",
    "rewards",
    "reward_weights",
    "schedule",
    "safety_filter",
    "safety_distance",
    "safety_gain",
)
