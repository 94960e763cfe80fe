"""The batched formation simulator: B independent swarms of N robots, one step function.

Every environment API (PettingZoo, Gymnasium, the native vector env) runs this class;
they only pack its arrays into their own containers. Every batch resets and steps on one
path, the fused numba pass of :mod:`formation_env.core.fast`, each swarm reading its
shape's tables through its slot in the shape bank (:mod:`formation_env.core.shape_bank`);
then the compiled formation pass (:mod:`formation_env.core.formation_pass`). The test
suite's numpy oracle (``tests/reference_core.py``, numpy dynamics and geometry, then the
compiled assembly of :mod:`formation_env.core.assembly`) subclasses this class; the
equivalence tests hold the two equal.

State (all float64 unless stated)::

    pose      (B, N, 3)  x, y, heading θ (world frame; θ ≡ 0 for point robots)
    control   (B, N, 2)  last applied control, normalised to [−1, 1]
    t         (B,)       int64 steps since the swarm's reset
    latched   (B, N)     bool, the robot has latched its phase-2 EFD target
    phase     (B, N)     the EFD parameter of that target (advances at ω = tracking_rate)
    shapes    list[Shape] of length B (one shared object unless a shape_sampler is set)

After every reset/step the geometry (F, ∇F, closest curve point, neighbours) is cached,
and :meth:`formation_infos`, :meth:`spring_error` and the env wrappers read it.
Randomness: only from the numpy Generators passed to :meth:`reset`, one per swarm, drawn
in a fixed order (shape, positions, headings), so swarm b of a batch equals a single env
seeded like it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from formation_env import metrics, rewards
from formation_env._jit import kernel_array
from formation_env.core.fast import (
    FLAG_IN_FORMATION,
    FLAG_SLOT0,
    FLAG_SLOT1,
    FusedOutputs,
    FusedStatic,
    StepParams,
    fused_reset,
    fused_step,
    geometry_views,
    merge_rows,
    zero_outputs,
)
from formation_env.core.formation_pass import (
    PassInputs,
    PassParams,
    formation_pass,
    new_pass_outputs,
)
from formation_env.core.layout import OBS_INDEX, obs_bounds, obs_dim
from formation_env.core.reductions import SWARM_MEAN_COLUMNS, swarm_means
from formation_env.core.shape_bank import ShapeBank
from formation_env.dynamics import wrap_angle
from formation_env.neighbors import Neighbors, two_nearest
from formation_env.safety.barrier import barrier_filter
from formation_env.safety.barrier_params import barrier_params
from formation_env.task.schedule import FramedShape, FramePose, StepPoses, identity_pose
from formation_env.task.spacing import Ring, desired_gap
from formation_env.task.success import (
    episode_success,
    success_criterion,
    update_counters,
)
from formation_env.task.task_config import TaskConfig

__all__ = [
    "FormationCore",
    "StepResult",
    "check_memory",
    "check_shape",
    "check_schedule_fits",
    "check_shape_fits",
    "resolve_shape",
]

_MAX_SPAWN_TRIES = 200
_DENSE_SPAWN_MAX_N = 512


def _close_later(p: NDArray[np.float64], ms: float) -> NDArray[np.bool_]:
    """``close[j]``: robot j has an earlier robot i < j closer than ``ms``.

    Dense (N, N) distances for small swarms; a KD-tree above ``_DENSE_SPAWN_MAX_N`` keeps a
    10,000-robot reset in O(N) memory instead of 1.6 GB. Both give the same flags.
    """
    n = p.shape[0]
    if n <= _DENSE_SPAWN_MAX_N:
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)  # (N, N)
        return np.tril(d < ms, k=-1).any(axis=1)
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(ms, output_type="ndarray")  # (K, 2), i < j, d <= ms
    close = np.zeros(n, dtype=bool)
    if pairs.size:
        d = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=-1)
        close[pairs[d < ms, 1]] = True
    return close


def check_shape(obj: Any) -> Any:
    """Raise a ValueError unless ``obj`` is a :class:`formation_env.shapes.Shape`."""
    from formation_env.shapes import Shape

    if not isinstance(obj, Shape):
        raise ValueError(f"expected a formation_env.shapes.Shape, got {type(obj).__name__}")
    return obj


#: bytes a core holds per robot: its state (~0.4 kB) and the fused step's pooled output
#: sets (~0.38 kB each, up to four alive), rounded up
BYTES_PER_ROBOT = 2048
#: the curve must keep this many d_des from the arena's wall (room to arrive and space out)
ARENA_MARGIN_D_DES = 1.0


def _physical_memory() -> int | None:
    """Total physical memory in bytes, or None where the platform does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):  # non-POSIX
        return None


def check_memory(num_swarms: int, n_robots: int) -> None:
    """Refuse a batch whose arrays cannot fit in this machine's memory, before allocating.

    Why: numpy would otherwise fail with a MemoryError only after seconds of work (or
    the machine would swap); an estimate up front names the numbers.
    """
    need = int(num_swarms) * int(n_robots) * BYTES_PER_ROBOT
    have = _physical_memory()
    if have is not None and need > have:
        raise ValueError(
            f"{num_swarms} swarm(s) × {n_robots} robots need about {need / 2**30:.3g} GiB "
            f"(≈{BYTES_PER_ROBOT} bytes per robot), more than this machine's "
            f"{have / 2**30:.3g} GiB of memory"
        )


def check_shape_fits(shape: Any, config: TaskConfig) -> Any:
    """Refuse a shape the task cannot form: outside the arena, or too small for the swarm.

    Why: positions are clamped to the arena, so a curve outside it (or one larger than
    the arena) is unreachable and the observations are clipped silently; a curve much
    smaller than the spacing d_des or the curve tolerance cannot hold a formation. Both
    would only show up as a success rate of 0.

    Returns:
        ``shape``, for chaining.
    """
    a = config.arena_half_size
    margin = ARENA_MARGIN_D_DES * config.d_des
    curve = shape.sample(512)
    lo, hi = curve.min(axis=0), curve.max(axis=0)
    if float(np.max(hi - lo)) > 2.0 * (a - margin):
        raise ValueError(
            f"shape {shape.name!r} spans {float(np.max(hi - lo)):.4g} but the arena is only "
            f"{2 * a:.4g} wide (arena_half_size={a:g}, and the curve must keep {margin:g} "
            "from the wall): enlarge the arena or shrink the shape"
        )
    reach = float(np.max(np.abs(np.concatenate([lo, hi]))))
    if reach > a - margin:
        raise ValueError(
            f"shape {shape.name!r} reaches {reach:.4g} from the origin (bounding box "
            f"x {lo[0]:.4g}..{hi[0]:.4g}, y {lo[1]:.4g}..{hi[1]:.4g}), outside the arena "
            f"[-{a:g}, {a:g}]² less a margin of {margin:g}: move it inside"
        )
    least = max(config.d_des, config.curve_tolerance)
    if float(shape.size) < least:
        raise ValueError(
            f"shape {shape.name!r} has size {float(shape.size):.4g}, below max(d_des, "
            f"curve_tolerance) = {least:g}: robots spaced d_des apart cannot form it"
        )
    return shape


#: seconds between the frame poses at which the shape-frame image of the arena is sampled
#: for the closest-point grid (:func:`_shape_frame_reach`; coverage only, not a check)
_FIT_CHECK_STEP = 0.25
#: the largest half-size of that grid, in arena half-sizes (1024 cells a side, ~100 MB):
#: a robot outside it takes the full search, so a bound costs speed, never correctness
_GRID_HALF_MAX = 4.0


def check_schedule_fits(shapes: Sequence[Any], config: TaskConfig) -> None:
    """Refuse a schedule that the episode cannot run as given, naming the time and the
    numbers: a ``shape_index`` or ``pose_fn`` whose answer is not valid at some time
    (:meth:`FormationSchedule.index_at`, :meth:`FrameMotion.pose`), a target that leaves
    the arena (less the static tasks' margin) or shrinks below what the swarm can form
    (:func:`check_shape_fits` for a moving target), or a curve that moves faster than the
    ``frame_velocity`` observation's bound (it would be clipped silently).

    Why it is exact: the core evaluates a schedule only at its swarms' step times k·dt,
    k = 0 .. ``max_cycles`` (:func:`~formation_env.task.schedule.step_times`), and every
    one of them is checked, so no motion, however fast, slips between the samples. At
    each, the curve's reach and speed are maximised over its convex hull
    (:class:`~formation_env.task.schedule.CurveHull`), exact up to the curve's sampling
    (half an arc between 4096 samples, added, so the check never accepts a curve that
    leaves). Every shape is checked at every pose, whether or not it is the target then: a
    conservative test, and one that does not depend on how the schedule switches. The
    poses are taken in chunks (:data:`~formation_env.task.schedule.STEP_CHUNK`), so the
    memory does not grow with the episode's length; the time does, about 1 s per 10⁶
    steps of a moving target.
    """
    from formation_env.task.schedule import curve_hull, curve_reach, curve_speed, step_times

    schedule = config.schedule
    a = config.arena_half_size
    margin = ARENA_MARGIN_D_DES * config.d_des
    least = max(config.d_des, config.curve_tolerance)
    if schedule.motion is None:
        for shape in shapes:
            check_shape_fits(shape, config)
    else:  # the bound of the frame_velocity observation (a moving task has that field)
        fastest = float(obs_bounds(config)[1][OBS_INDEX["frame_velocity"].start])
    hulls = [] if schedule.motion is None else [curve_hull(shape) for shape in shapes]
    for times in step_times(config.max_cycles, config.dt):
        if schedule.shape_index is not None:
            schedule.index_at(times)  # refuses a bad index at the first time it occurs
        if schedule.motion is None:
            continue
        pose = schedule.pose_at(times)
        for shape, hull in zip(shapes, hulls):
            reach = curve_reach(hull, pose)
            worst = int(np.argmax(reach))
            if reach[worst] > a - margin:
                raise ValueError(
                    f"shape {shape.name!r} of the schedule reaches {reach[worst]:.4g} from the "
                    f"origin at t = {times[worst]:g} s, outside the arena [-{a:g}, {a:g}]² less "
                    f"a margin of {margin:g}: shorten the path, shrink the scale or enlarge "
                    "the arena"
                )
            size = pose.scale * float(shape.size)
            worst = int(np.argmin(size))
            if size[worst] < least:
                raise ValueError(
                    f"shape {shape.name!r} of the schedule shrinks to size {size[worst]:.4g} "
                    f"at t = {times[worst]:g} s, below max(d_des, curve_tolerance) = "
                    f"{least:g}: robots spaced d_des apart cannot form it"
                )
            speed = curve_speed(hull, pose, fastest)
            worst = int(np.argmax(speed))
            if speed[worst] > fastest:
                raise ValueError(
                    f"shape {shape.name!r} of the schedule moves at {speed[worst]:.4g} units/s "
                    f"at t = {times[worst]:g} s, faster than the frame_velocity observation's "
                    f"bound {fastest:g}, which would clip it: slow the "
                    "path, the turn or the scaling"
                )


def _shape_frame_reach(config: TaskConfig) -> float:
    """The largest coordinate of a robot in the shape frame over the episode (positions
    stay in the arena, so the corners of its image bound them), with a 5 % margin for the
    motion between the sampled poses; the arena's half size where the image is no larger,
    and at most :data:`_GRID_HALF_MAX` arena half-sizes.

    Why: the fused step's closest-point grid must cover where the robots can be in the
    shape frame, or the robots outside it take the full search (several times slower).
    The cap: a tiny scale or a far path would make the grid grow as 1/s² (gigabytes);
    beyond it the rare robots take the full search. The poses are sampled every
    :data:`_FIT_CHECK_STEP` s in chunks, so the memory does not grow with the episode.
    """
    from formation_env.task.schedule import STEP_CHUNK

    a = config.arena_half_size
    corners = np.array([[a, a], [-a, a], [-a, -a], [a, -a]], dtype=np.float64)
    count = math.ceil((config.episode_seconds + _FIT_CHECK_STEP) / _FIT_CHECK_STEP)
    reach = 0.0
    for i0 in range(0, count, STEP_CHUNK):
        # i·0.25 is exact: bit for bit np.arange(0, T + 0.25, 0.25), in pieces
        times = np.arange(i0, min(i0 + STEP_CHUNK, count), dtype=np.float64) * _FIT_CHECK_STEP
        pose = config.schedule.pose_at(times)
        framed = FramedShape(None, pose.center[:, None, :], pose.angle[:, None],
                             pose.scale[:, None])  # fmt: skip
        reach = max(reach, float(np.max(np.abs(framed.to_shape_frame(corners[None, :, :])))))
    if reach <= a * (1.0 + 1e-12):
        return a  # the arena's own grid at rest
    return min(1.05 * reach, _GRID_HALF_MAX * a)


def _announce_compilation() -> None:
    """Tell the user once if the fused step (the longest compilation) is not cached."""
    from formation_env._numba_cache import announce_if_cold
    from formation_env.core.fast import _step_serial

    announce_if_cold(_step_serial)


def resolve_shape(spec: Any) -> Any:
    """A ``Shape`` from a library name, a file path or a ``Shape``."""
    from formation_env.shapes import Shape, load_shape

    if isinstance(spec, Shape):
        return spec
    return check_shape(load_shape(spec))


class StepResult(NamedTuple):
    """What one batched step returns.

    Attributes:
        obs: ``(B, N, OBS_DIM)`` float32, a fresh array (never reused).
        reward: ``(B, N)`` float64, weighted sum of the terms.
        terms: term name -> ``(B, N)`` float64, unweighted.
        truncated: ``(B,)`` bool, the swarm reached ``max_cycles``.
    """

    obs: NDArray[np.float32]
    reward: NDArray[np.float64]
    terms: dict[str, NDArray[np.float64]]
    truncated: NDArray[np.bool_]


class FormationCore:
    """B swarms × N robots, stepped together (no Python loop over robots or swarms).

    Args:
        config: the task.
        num_swarms: B ≥ 1.
    """

    #: the path :meth:`reset` and :meth:`step` run (see :attr:`step_path`)
    STEP_PATH = "fused"

    def __init__(self, config: TaskConfig, num_swarms: int = 1) -> None:
        if not isinstance(config, TaskConfig):
            raise ValueError(f"config must be a TaskConfig, got {type(config).__name__}")
        if isinstance(num_swarms, bool) or not isinstance(num_swarms, (int, np.integer)):
            raise ValueError(f"num_swarms must be an integer >= 1, got {num_swarms!r}")
        if num_swarms < 1:
            raise ValueError(f"num_swarms must be an integer >= 1, got {num_swarms!r}")
        self.config = config
        self.B = int(num_swarms)
        self.N = config.n_robots
        B, N = self.B, self.N
        check_memory(B, N)
        _announce_compilation()
        self._check_spawn_density()
        #: the schedule's targets (switching, a moving frame), all built here, or None
        self.schedule = config.schedule
        #: the target changes over an episode: the framed reference path steps it
        self._dynamic = self.schedule is not None and not self.schedule.is_static
        self._moves = self._dynamic and self.schedule.moves
        if self.schedule is not None:
            self._plan: tuple[Any, ...] = tuple(
                check_shape(resolve_shape(s)) for s in self.schedule.shapes
            )
            check_schedule_fits(self._plan, config)
            self._fixed_shape = self._plan[0]
            self._plan_perimeters = np.array([float(s.perimeter) for s in self._plan])
            #: speed only: the schedule's target at each step count, evaluated once
            self._step_poses = StepPoses(self.schedule, config.dt)
            if self._dynamic:
                self._grid_half = _shape_frame_reach(config)
        elif config.shape_sampler is None:
            self._fixed_shape = check_shape_fits(resolve_shape(config.shape), config)
        else:
            self._fixed_shape = None
        #: the fused step's closest-point grid covers [−h, h]² of the shape frame: the
        #: arena, or with a moving target every shape-frame image of the arena
        self._grid_half = getattr(self, "_grid_half", config.arena_half_size)
        #: per swarm: the index of its present target in the schedule, and its frame pose
        self.shape_index = np.zeros(B, dtype=np.int64)
        self.frame_pose: FramePose = identity_pose(B)
        #: the frame as the fused step reads it, ``(B, 5)`` rows of (cx, cy, cos φ, sin φ, s)
        self._frame_array = np.tile(np.array([0.0, 0.0, 1.0, 0.0, 1.0]), (B, 1))
        self.frame_velocity = np.zeros((B, N, 2))
        self.shapes: list[Any] = [self._fixed_shape] * B
        self.obs_low, self.obs_high = obs_bounds(config)
        self._scale = config.action_scale  # (2,)
        self._weights = config.rewards.as_dict()
        #: the reward terms of this task: the spacing term only where there is a spacing
        self.term_names: tuple[str, ...] = rewards.term_names(config)
        #: the task's success criterion (:mod:`formation_env.task.success`)
        self.criterion = success_criterion(config)
        self._weight_array = np.array([self._weights[k] for k in rewards.TERM_NAMES])
        self._exists = metrics.neighbor_exists(N)  # (2,)
        self._unicycle = config.dynamics == "unicycle"
        #: the safety filter's constants (``safety_filter="barrier"``), or None
        self._safety = barrier_params(config) if config.safety_filter is not None else None
        # state
        self.pose = np.zeros((B, N, 3))
        self.control = np.zeros((B, N, 2))
        self.t = np.zeros(B, dtype=np.int64)
        self.latched = np.zeros((B, N), dtype=bool)
        self.phase = np.zeros((B, N))
        self.ready = np.zeros(B, dtype=bool)
        self._last_action = np.zeros((B, N, 2))
        self._center = np.zeros((B, 1, 2))
        self._shape_size = np.ones((B, 1))
        # geometry cache (filled by _geometry)
        self.F = np.zeros((B, N))
        self.G = np.zeros((B, N, 2))
        self.theta_c = np.zeros((B, N))
        self.curve_dist = np.zeros((B, N))
        self.curve_point = np.zeros((B, N, 2))
        self.tangent = np.zeros((B, N, 2))
        self.target = np.zeros((B, N, 2))
        self.nb = two_nearest(np.zeros((B, N, 2)), config.sensing_radius)
        self.obs = np.zeros((B, N, obs_dim(config)), dtype=np.float32)
        self.terms: dict[str, NDArray[np.float64]] = {k: np.zeros((B, N)) for k in self.term_names}
        # formation bookkeeping (_formation_pass): the ring along the curve and its link
        # errors (tasks with a spacing), the closest approach of two robots since the
        # reset and the number of consecutive formed samples, per swarm
        self._perimeter = np.ones(B)
        self.ring: Any = None
        self.gap_error = np.zeros((B, N))
        #: each swarm's mean link error, ``(B,)`` (tasks with a spacing)
        self.spacing_error = np.zeros(B)
        self.desired_gap = np.zeros(B)
        self.min_pair = np.full(B, np.inf)
        self.formed_run = np.zeros(B, dtype=np.int64)
        self.reward = np.zeros((B, N))
        #: the safety filter's last step, per robot: whether it changed the command, and
        #: by how much (m/s of the projection point; all False / 0 without a filter)
        self.safety_active = np.zeros((B, N), dtype=bool)
        self.safety_correction = np.zeros((B, N))
        #: the actions the last step moved with: the filter's output (with a filter)
        self.safety_action = np.zeros((B, N, 2))
        #: each swarm's entry in the shape bank (the fused path's per-swarm shape tables)
        self.shape_slot = np.zeros(B, dtype=np.int64)
        # speed only: the fused path's shape bank, its constants, its output buffers and
        # the last outputs (a reset of some swarms keeps the others' rows of them)
        self._bank: ShapeBank | None = None
        self._fused_static: Any = None  # a core.fast.FusedStatic once the fused step runs
        self._output_pool: list[tuple[Any, tuple]] = []  # see core.fast._outputs
        self._last_out: FusedOutputs | None = None
        #: the reward before the formation pass's spacing terms (the pass adds them)
        self._base_reward = np.zeros((B, N))
        self._arc_cache: NDArray[np.float64] | None = None
        self._pass_constants: PassParams | None = None
        self._se_cache: NDArray[np.float64] | None = None
        self._in_formation_cache: NDArray[np.bool_] | None = None
        self._means_cache: tuple[NDArray[np.float64], NDArray[np.bool_]] | None = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickle without the fused step's output pool: an unpickled array may be a view
        of a buffer, and the pool tells a free set by the reference counts of arrays that
        own their memory (see ``core.fast._outputs``)."""
        state = self.__dict__.copy()
        state["_output_pool"] = []
        state["_bank"] = None  # numba's typed list: rebuilt from the shapes on first use
        state["_fused_static"] = None
        return state

    # ------------------------------------------------------------------ properties
    @property
    def pos(self) -> NDArray[np.float64]:
        """Positions ``(B, N, 2)`` (a view of :attr:`pose`)."""
        return self.pose[..., :2]

    @property
    def step_path(self) -> str:
        """Which implementation :meth:`reset` and :meth:`step` run: ``"fused"``, one numba
        pass per robot (:mod:`formation_env.core.fast`, each swarm on its own shape), for
        every batch. (The test suite's numpy oracle, a subclass, names itself
        ``"reference"``; the equivalence tests hold the two equal.)"""
        return self.STEP_PATH

    def __repr__(self) -> str:
        return (
            f"FormationCore(B={self.B}, N={self.N}, dynamics={self.config.dynamics!r}, "
            f"step_path={self.step_path!r})"
        )

    @property
    def obs_dim(self) -> int:
        """Length of one robot's observation."""
        return self.obs.shape[-1]

    # ------------------------------------------------------------------ reset
    def _check_spawn_density(self) -> None:
        cfg = self.config
        sp = cfg.spawn
        if sp.positions is not None or self.N == 1:
            return
        ms = cfg.min_separation
        # random sequential packing jams near density 0.5; stay well below
        if self.N * math.pi * (0.5 * ms) ** 2 > 0.3 * sp.area:
            raise ValueError(
                f"cannot place {self.N} robots at least {ms:g} apart in the spawn region "
                f"{sp.low}..{sp.high}: enlarge the region or lower min_separation"
            )

    def _sample_positions(self, rng: np.random.Generator) -> NDArray[np.float64]:
        """Uniform positions in the spawn box, resampling robots that start too close."""
        cfg = self.config
        sp = cfg.spawn
        if sp.positions is not None:
            return np.array(sp.positions, dtype=np.float64)
        low, high = np.array(sp.low), np.array(sp.high)
        p = rng.uniform(low, high, size=(self.N, 2))  # (N, 2)
        ms = cfg.min_separation
        if ms <= 0.0 or self.N == 1:
            return p
        for _ in range(_MAX_SPAWN_TRIES):
            close = _close_later(p, ms)  # the later robot of each close pair
            n_bad = int(close.sum())
            if n_bad == 0:
                return p
            p[close] = rng.uniform(low, high, size=(n_bad, 2))
        raise ValueError(  # excluded by _check_spawn_density
            f"could not place {self.N} robots {ms:g} apart in {sp.low}..{sp.high}"
        )

    def reset(
        self,
        rngs: Sequence[np.random.Generator],
        index: Sequence[int] | NDArray[np.integer] | None = None,
    ) -> None:
        """Start new episodes for the swarms in ``index`` (default: all).

        Args:
            rngs: one Generator per swarm (length B); swarm b draws only from ``rngs[b]``.
            index: the swarms to reset.
        """
        if len(rngs) != self.B:
            raise ValueError(f"need {self.B} generators (one per swarm), got {len(rngs)}")
        idx = np.arange(self.B) if index is None else np.asarray(index, dtype=np.int64).reshape(-1)
        if idx.size == 0:
            return
        cfg = self.config
        sp = cfg.spawn
        for b in idx.tolist():
            rng = rngs[b]
            if cfg.shape_sampler is not None:
                self.shapes[b] = check_shape_fits(check_shape(cfg.shape_sampler(rng)), cfg)
            elif self._dynamic:
                self.shapes[b] = self._plan[0]
            self.pose[b, :, :2] = self._sample_positions(rng)
            if not self._unicycle:
                self.pose[b, :, 2] = 0.0
            elif sp.heading is not None:
                self.pose[b, :, 2] = wrap_angle(sp.heading)
            else:
                self.pose[b, :, 2] = wrap_angle(rng.uniform(-math.pi, math.pi, size=self.N))
            shape = self.shapes[b]
            self._center[b, 0] = shape.center
            self._shape_size[b, 0] = float(shape.size)
            self._perimeter[b] = float(shape.perimeter)
        if cfg.spacing is not None:
            self.desired_gap = desired_gap(cfg.spacing, cfg.d_des, self._perimeter, self.N)
        self.control[idx] = 0.0
        self._last_action[idx] = 0.0
        self.safety_active[idx] = False
        self.safety_correction[idx] = 0.0
        self.safety_action[idx] = 0.0
        self.t[idx] = 0
        self.latched[idx] = False
        self.phase[idx] = 0.0
        self.ready[idx] = True
        if self._dynamic:
            self.shape_index[idx] = 0
            self._update_frame(self.t)
        self._reset_rows(idx)
        self.min_pair[idx] = np.inf
        self.formed_run[idx] = 0
        self._formation_pass(idx)

    # ------------------------------------------------------------------ step
    def step(self, action: NDArray[np.float64]) -> StepResult:
        """Advance every swarm by one control period.

        Args:
            action: ``(B, N, 2)`` finite normalised actions; values outside [−1, 1] are
                clipped here (the env wrappers validate shape and finiteness).

        Returns:
            A :class:`StepResult`.
        """
        if not self.ready.all():
            raise RuntimeError("reset() every swarm before step()")
        if self._dynamic:  # the target at the step's end; a switch unlatches
            switched = self._update_frame(self.t + 1)
            self.latched = self.latched & ~switched[:, None]
        if self._safety is not None:  # both step paths move the filtered command
            filtered = barrier_filter(self.pose, action, self._safety, validate=False)
            action = self.safety_action = filtered.action
            self.safety_active = filtered.active
            self.safety_correction = filtered.correction
        return self._advance(action)

    # ------------------------------------------------------------------ the fused path
    def _shape_bank(self) -> ShapeBank:
        """The fused path's shape bank, made on first use with the slots of every swarm
        that has a shape (a core unpickles without one)."""
        if self._bank is None:
            from formation_env.core.closest import GRID_CELLS

            cfg = self.config
            # a larger shape-frame region (a moving target) keeps the arena grid's cells
            cells = math.ceil(GRID_CELLS * self._grid_half / cfg.arena_half_size - 1e-9)
            self._bank = ShapeBank(self._grid_half, cells)
            self._assign_slots([b for b in range(self.B) if self.shapes[b] is not None])
        return self._bank

    def _assign_slots(self, rows: Sequence[int]) -> None:
        """The bank slots of the swarms ``rows`` after their shape changed (all of them
        anew when the bank is crowded with shapes no swarm uses any more)."""
        bank = self._shape_bank()
        if bank.crowded(self.B):
            bank.clear()
            rows = [b for b in range(self.B) if self.shapes[b] is not None]
        for b in rows:
            self.shape_slot[b] = bank.slot_of(self.shapes[b])

    def _fused_constants(self) -> Any:
        """The fused kernel's constants (a :class:`~formation_env.core.fast.FusedStatic`):
        the step's parameters, from the config once, and the shape bank's entries."""
        bank = self._shape_bank()
        static = self._fused_static
        if static is not None and static.bank is bank.entries:
            return static
        cfg = self.config
        params = StepParams(
            dt=float(cfg.dt),
            v_max=float(cfg.limits.v_max),
            w_max=float(cfg.limits.w_max),
            action_scale_0=float(self._scale[0]),
            action_scale_1=float(self._scale[1]),
            arena_half_size=float(cfg.arena_half_size),
            phase_advance=float(cfg.tracking_rate * cfg.dt),
            curve_tolerance=float(cfg.curve_tolerance),
            d_des=float(cfg.d_des),
            spring_saturation=float(cfg.spring_saturation),
            robot_radius=float(cfg.limits.radius),
            sensing_radius=float(cfg.sensing_radius),
            spring_tolerance=float(cfg.spring_tolerance),
            unicycle=bool(self._unicycle),
            slot0_exists=bool(self._exists[0]),
            slot1_exists=bool(self._exists[1]),
            arc_length=cfg.spacing is not None,
            weights=kernel_array(self._weight_array),
            obs_low=kernel_array(self.obs_low, np.float32),
            obs_high=kernel_array(self.obs_high, np.float32),
        ) if static is None else static.params  # fmt: skip
        self._fused_static = FusedStatic.of(params=params, bank=bank.entries)
        return self._fused_static

    def _frame_rows(self, rows: Any = slice(None)) -> NDArray[np.float64] | None:
        """The frame of the swarms ``rows`` as the kernel reads it, ``(B', 5)`` rows of
        (cx, cy, cos φ, sin φ, s); ``None`` for a target at rest."""
        if not self._dynamic:
            return None
        return self._frame_array[rows]

    def _advance(self, action: NDArray[np.float64]) -> StepResult:
        """The fused kernel's step, after the schedule and the filter. No exposed array
        shares memory with one of an earlier step that is still referenced (output
        buffers are reused only once unreferenced)."""
        static = self._fused_constants()
        out = fused_step(
            self, action, static, self.shape_slot, self._center[:, 0], self._frame_rows()
        )
        # a unicycle's control is its clipped action (the reference path shares it too)
        self._adopt(out, out.control if self._unicycle else np.clip(action, -1.0, 1.0))
        self.t += 1
        self._formation_pass(None)
        return StepResult(self.obs, self.reward, self.terms, self.t >= self.config.max_cycles)

    def _reset_rows(self, idx: NDArray[np.int64]) -> None:
        """The state after a reset of the swarms ``idx`` (spawned, at rest), through the
        step's kernel; the other swarms keep the rows of the last outputs."""
        self._assign_slots(idx.tolist())
        static = self._fused_constants()
        sub = fused_reset(
            self.pose[idx], static, self.shape_slot[idx], self._center[idx, 0],
            self._frame_rows(idx),
        )  # fmt: skip
        base = self._last_out
        if idx.size == self.B and bool(np.all(idx == np.arange(self.B))):
            merged = sub
        else:
            if base is None:  # swarms never reset yet: zeros, until they are
                base = zero_outputs(self.B, self.N, self.obs_dim)
            merged = merge_rows(base, sub, idx)
        last_action = self._last_action.copy()
        last_action[idx] = 0.0
        self._adopt(merged, last_action)

    def _adopt(self, out: FusedOutputs, last_action: NDArray[np.float64]) -> None:
        """Take a fused step's (or reset's) outputs as the core's state and caches."""
        geometry = geometry_views(out.geometry)
        self._last_out = out
        self._means_cache = (out.swarm_means, out.all_in)
        self.pose = out.pose
        self.control = out.control
        self._last_action = last_action
        self.F = geometry.F
        self.G = geometry.G
        self.theta_c = geometry.theta
        self.curve_dist = geometry.distance
        self.curve_point = geometry.curve_point
        self.tangent = geometry.tangent
        self.target = geometry.target
        self.phase = out.phase
        self._se_cache = geometry.spring_error
        self._arc_cache = geometry.arc
        self.latched = out.latched
        self._in_formation_cache = out.flags[..., FLAG_IN_FORMATION]
        self.nb = Neighbors(
            index=out.nb_index,
            rel=out.nb_features[..., :2],
            dist=out.nb_features[..., 2],
            mask=out.flags[..., FLAG_SLOT0 : FLAG_SLOT1 + 1],
        )
        self.obs = out.obs
        self.terms = dict(zip(rewards.TERM_NAMES, out.terms))
        self.reward = self._base_reward = out.reward

    # ------------------------------------------------------------------ schedule
    def _update_frame(self, steps: NDArray[np.int64]) -> NDArray[np.bool_]:
        """The schedule's target of every swarm at ``steps (B,)`` steps since its reset:
        shape, frame pose, perimeter and desired gap. Returns ``(B,)``: the swarms whose
        shape switched. (The poses come from a table per step, :class:`StepPoses`.)"""
        cfg = self.config
        self.frame_pose, k, self._frame_array = self._step_poses.at(steps)
        switched = k != self.shape_index
        self.shape_index = k
        rows = np.nonzero(switched)[0].tolist()
        for b in rows:
            shape = self._plan[k[b]]
            self.shapes[b] = shape
            self._shape_size[b, 0] = float(shape.size)  # F is the shape's own IP value
        if rows:
            self._assign_slots(rows)
        self._perimeter = self.frame_pose.scale * self._plan_perimeters[k]
        self.desired_gap = desired_gap(cfg.spacing, cfg.d_des, self._perimeter, self.N)
        return switched

    def target_curve(self, b: int, n: int = 720) -> NDArray[np.float64]:
        """The present target curve of swarm ``b`` in the world, ``(n, 2)`` (for drawing)."""
        if not self._dynamic:
            return np.asarray(self.shapes[b].sample(n), dtype=np.float64)
        return self._framed(self.shapes[b], [b]).sample(n)[0]

    def target_extent(self) -> NDArray[np.float64] | None:
        """Points ``(M, 2)`` that every target curve of the episode stays within (every
        shape of the schedule at frame poses over the episode), or ``None`` for a target
        that does not move or switch (the view of the drawings)."""
        if not self._dynamic:
            return None
        from formation_env.task.schedule import STEP_CHUNK

        # the corners of the box of the framed curves (a view needs no more), poses every
        # second taken in chunks, so the memory does not grow with the episode
        count = math.ceil(self.config.episode_seconds + 1.0)  # np.arange's count
        lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
        for i0 in range(0, count, STEP_CHUNK // 128):
            times = np.arange(i0, min(i0 + STEP_CHUNK // 128, count), dtype=np.float64)
            pose = self.schedule.pose_at(times)
            for s in self._plan:
                pts = FramedShape(s, pose.center[:, None, :], pose.angle[:, None],
                                  pose.scale[:, None]).sample(90).reshape(-1, 2)  # fmt: skip
                lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])

    def _framed(self, shape: Any, rows: Any) -> FramedShape:
        """``shape`` under the frame poses of the swarms ``rows``, shaped to broadcast
        against ``(len(rows), N, ...)`` inputs."""
        p = self.frame_pose.take(rows)
        return FramedShape(shape, p.center[:, None, :], p.angle[:, None], p.scale[:, None])

    def _frame_fields(self) -> None:
        """The frame's velocity at each robot's closest curve point (world, and in the
        robot frame as the observation's ``frame_velocity``)."""
        from formation_env.core.assembly import FrameMotion, ObsColumns, frame_fields

        p = self.frame_pose
        j = OBS_INDEX["frame_velocity"].start
        self.frame_velocity = np.empty((self.B, self.N, 2))
        motion = FrameMotion(
            center=np.ascontiguousarray(p.center),
            velocity=np.ascontiguousarray(p.velocity),
            angular_rate=np.ascontiguousarray(p.angular_rate),
            relative_scale_rate=np.ascontiguousarray(p.scale_rate / p.scale),
        )
        target = ObsColumns(
            obs=self.obs,
            column=j,
            low=kernel_array(self.obs_low[j : j + 2], np.float32),
            high=kernel_array(self.obs_high[j : j + 2], np.float32),
        )
        frame_fields(
            np.ascontiguousarray(self.pose), np.ascontiguousarray(self.curve_point), motion,
            self.frame_velocity, target,
        )  # fmt: skip

    def _pass_params(self) -> PassParams:
        """The formation pass's constants (built once)."""
        if self._pass_constants is None:
            cfg = self.config
            j = OBS_INDEX["ring_ahead_error"].start  # the four ring fields are consecutive
            self._pass_constants = PassParams(
                head_breaks=cfg.spacing == "fixed",
                curve_tolerance=float(self.criterion.curve_tolerance),
                w_spacing=float(cfg.rewards.spacing),
                w_precision=float(cfg.rewards.spacing_precision),
                obs_column=j,
                obs_low=kernel_array(self.obs_low[j : j + 4], np.float32),
                obs_high=kernel_array(self.obs_high[j : j + 4], np.float32),
                in_formation_column=len(rewards.TERM_NAMES)
                + SWARM_MEAN_COLUMNS.index("in_formation"),
                reward_column=len(rewards.TERM_NAMES) + SWARM_MEAN_COLUMNS.index("reward"),
            )
        return self._pass_constants

    def _count(self, rows: NDArray[np.int64] | None, nearest: NDArray[np.float64]) -> None:
        """One sample of the success counters of a task without a spacing, for the
        swarms ``rows`` (all with None: a reset counts only the swarms it resets; with a
        spacing the formation pass counts)."""
        if rows is None:
            update_counters(self.criterion, self.curve_dist, nearest, self.formed_run,
                            self.min_pair)  # fmt: skip
            return
        run, pair = self.formed_run[rows], self.min_pair[rows]
        update_counters(self.criterion, self.curve_dist[rows], nearest[rows], run, pair)
        self.formed_run[rows] = run
        self.min_pair[rows] = pair

    def _formation_pass(self, count_rows: NDArray[np.int64] | None) -> None:
        """The swarm-level part of a step, after the per-robot kernel: the ring along the
        curve, its link errors, the ring observations and the spacing reward term (tasks
        with a spacing), and the closest approach and formed-run counters of the success
        criterion (:mod:`formation_env.task`) of the swarms ``count_rows`` (every swarm
        with None). Batch-first over ``(B, N)``; from the same per-robot results the pass
        gives the same bits, so a reset of some swarms recomputes the others' unchanged."""
        cfg = self.config
        crit = self.criterion
        nearest = self.nb.dist[..., 0] if self.N > 1 else np.full((self.B, 1), np.inf)
        if cfg.spacing is None:
            self._count(count_rows, nearest)
            return
        arc = self._arc_cache  # (B, N), from the step
        want = self.desired_gap  # (B,), set at reset from each swarm's perimeter
        counted = np.zeros(self.B, dtype=bool)
        counted[slice(None) if count_rows is None else count_rows] = True
        inputs = PassInputs(
            arc=np.ascontiguousarray(arc, dtype=np.float64),
            curve_dist=np.ascontiguousarray(self.curve_dist, dtype=np.float64),
            nearest=np.ascontiguousarray(nearest, dtype=np.float64),
            base_reward=np.ascontiguousarray(self._base_reward, dtype=np.float64),
            perimeter=np.ascontiguousarray(self._perimeter, dtype=np.float64),
            desired_gap=np.ascontiguousarray(want, dtype=np.float64),
            gap_limit=np.ascontiguousarray(crit.gap_limit(want), dtype=np.float64),
            counted=counted,
        )
        means = self.swarm_means()  # of the per-robot results; the pass updates two columns
        out = new_pass_outputs(self.obs, self.formed_run, self.min_pair, means)
        formation_pass(inputs, self._pass_params(), out)
        self.ring = Ring(out.order, inputs.arc, out.ahead, out.behind, out.head, out.tail)
        self.gap_error = out.gap_error
        self.spacing_error = out.spacing_error
        self.terms["spacing"] = out.spacing
        self.terms["spacing_precision"] = out.precision
        self.reward = out.reward
        # "in formation" of a task with a spacing is the robot's share of the success test
        # (the kernel's flag is the spring test, the v0 definition)
        self._in_formation_cache = out.formed
        self._means_cache = (out.means, out.all_in)
        if self._moves:
            self._frame_fields()

    def formation_infos(self) -> dict[str, NDArray]:
        """Swarm-level formation infos, each ``(B,)``: ``formed`` (the success criterion's
        test at this sample), ``formed_seconds`` (how long it has held), ``success``
        (:meth:`success`), ``min_pair_distance`` (closest approach since the reset, as
        sensed: at least the sensing radius where no pair came that close) and, on a task
        with a spacing, ``spacing_error`` (mean link error along the curve)."""
        out: dict[str, NDArray] = {
            "formed": self.formed_run > 0,
            "formed_seconds": self.formed_run * self.config.dt,
            "success": self.success(),
            "min_pair_distance": self.min_pair.copy(),
        }
        if self.config.spacing is not None:
            out["spacing_error"] = self.spacing_error.copy()
        return out

    def formation_info(self, b: int) -> dict[str, float | bool]:
        """:meth:`formation_infos` of swarm ``b`` as Python scalars (the multi-agent env's
        per-step infos; cheaper than slicing the arrays)."""
        run = int(self.formed_run[b])
        pair = float(self.min_pair[b])
        out: dict[str, float | bool] = {
            "formed": run > 0,
            "formed_seconds": run * self.config.dt,
            "success": episode_success(self.criterion, run, pair),
            "min_pair_distance": pair,
        }
        if self.config.spacing is not None:
            out["spacing_error"] = float(self.spacing_error[b])
        return out

    def success(self) -> NDArray[np.bool_]:
        """Whether each swarm's episode would succeed if it ended now, ``(B,)``
        (:func:`formation_env.task.success.episode_success`)."""
        return episode_success(self.criterion, self.formed_run, self.min_pair)

    # ------------------------------------------------------------------ reporting
    def swarm_means(self) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Per-swarm means of the current step's results: ``(means (B, K + 4), all_in (B,))``
        (see :func:`formation_env.core.reductions.swarm_means`; the fused step computes
        them in its own pass)."""
        if self._means_cache is not None:
            return self._means_cache
        return swarm_means(
            self.curve_dist, self.spring_error(), self.in_formation(),
            tuple(self.terms[k] for k in rewards.TERM_NAMES), self.reward,
        )  # fmt: skip

    def mean_reward(self) -> NDArray[np.float64]:
        """The reward of each swarm, ``(B,)``: the mean over its robots (the Gymnasium and
        vector envs' reward; a column of :meth:`swarm_means`)."""
        means, _ = self.swarm_means()
        return means[:, len(rewards.TERM_NAMES) + SWARM_MEAN_COLUMNS.index("reward")]

    def spring_error(self) -> NDArray[np.float64]:
        """Mean ``|d − d_des|`` over sensed neighbours, ``(B, N)`` (0 where none sensed)."""
        if self._se_cache is not None:
            return self._se_cache
        return metrics.spring_error(self.nb.dist, self.nb.mask, self.config.d_des)

    def in_formation(self) -> NDArray[np.bool_]:
        """Per-robot in-formation flags ``(B, N)``: on a task with a spacing the robot's
        share of the success criterion's test (:func:`formation_env.task.success.
        robots_formed`: on the curve, its link within tolerance); on a v0 task the spring
        test of :func:`formation_env.metrics.in_formation` (the paper's acceptance)."""
        if self._in_formation_cache is not None:
            return self._in_formation_cache
        cfg = self.config
        return metrics.in_formation(
            self.curve_dist,
            self.nb.dist,
            self.N,
            cfg.d_des,
            cfg.curve_tolerance,
            cfg.spring_tolerance,
        )

    def state_vector(self) -> NDArray[np.float32]:
        """Global state per swarm, ``(B, N·OBS_DIM + 1)``: every robot's observation and
        the elapsed fraction of the episode (for centralised critics)."""
        tail = (self.t / self.config.max_cycles).astype(np.float32)[:, None]
        return np.concatenate([self.obs.reshape(self.B, -1), tail], axis=1)
